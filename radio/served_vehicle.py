"""One vehicle as a radio bridge serves it: what the bridge keeps about it, and opening its
MAVLink link (emulated or real) with the config's link models."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, cast

from deploy.base import wire
from deploy.base.config import DeployConfig, RadioSection
from deploy.base.linkmodel import DelayLine, LinkModel, LinkModelConfig
from radio.commander import CommanderMode
from radio.mavlink_codec import Heartbeat, LocalPosition
from radio.startup import CommandOutcome, OffboardStartup
from radio.transport import Transport
from radio.vehicle_link import VehicleLink
from radio.watchdog import CommandWatchdog, LatencyWindow, WatchdogParams


@dataclass(eq=False, slots=True)
class Vehicle:
    """Everything the bridge keeps about agent ``agent``'s vehicle."""

    agent: int
    link: VehicleLink
    transport: Transport
    watchdog: CommandWatchdog
    commands: DelayLine[wire.VelocityCommand] | None
    latency: LatencyWindow
    latency_before_start: LatencyWindow
    readable: bool = False
    woken: bool = False
    due: float = 0.0
    failed_noted: bool = False
    startup_failures: int = 0
    failure: str = ""
    retry_at: float = 0.0
    ready_once: bool = False
    engage: OffboardStartup | None = None
    engage_base: int = 0
    engage_seen: dict[int, CommandOutcome | None] = field(default_factory=dict)
    engage_hb: Heartbeat | None = None
    engage_retry_at: float = 0.0
    engages: int = 0
    engage_failures: int = 0
    heartbeat: Heartbeat | None = None
    heard_at: float | None = None  # the last heartbeat or telemetry from the vehicle
    pose: LocalPosition | None = None
    pose_seq: int = 0
    land_sent: CommandOutcome | None = None
    landing: bool = False
    off_ring: bool = False  # its agent is off the cloud's ring: landed, commands dropped
    last_report: tuple[Any, ...] = ()
    last_published: tuple[Any, ...] = ()  # what its last published status said to the agents
    refresh_at: float = -math.inf  # its status is published at its next look from then on


def make_line(config: LinkModelConfig, rng: Any) -> DelayLine[Any] | None:
    """A DelayLine for ``config``, or None for a perfect link (the cheap path)."""
    return None if config.is_perfect else DelayLine(LinkModel(config, rng))


def open_vehicle(
    cfg: DeployConfig,
    radio: RadioSection,
    watchdog: WatchdogParams,
    agent: int,
    clock: Callable[[], float],
    on_latency: Callable[[float, bool], None],
) -> Vehicle:
    """The link of agent ``agent`` (MAVLink system id ``agent``): emulated
    (127.0.0.1:vehicles.port(agent)) or the ``vehicles.real`` URI (``udpout``: send there;
    ``udpin``: bind there, answer the talker), sending ``cfg.setpoint_mode(agent)``'s setpoints.
    ``on_latency(sample [s], after_start)``."""
    real = {r.agent: r for r in cfg.vehicles.real}.get(agent)
    peer: tuple[str, int] | None = ("127.0.0.1", cfg.vehicles.port(agent))
    local = ("127.0.0.1", 0)
    if real is not None:
        kind, host, port = real.endpoint
        peer, local = ((host, port), ("0.0.0.0", 0)) if kind == "udpout" else (None, (host, port))
    mode = cast(CommanderMode, cfg.setpoint_mode(agent))  # "auto" resolved per vehicle
    link = VehicleLink(
        agent,
        peer or ("0.0.0.0", 0),
        local[1],
        local_host=local[0],
        mode=mode,
        rate_hz=radio.setpoint_rate_hz,
        local_position_hz=cfg.vehicles.local_position_rate(mode),
    )
    link.commander.clock = clock  # position_velocity integrates on the radio's clock
    mav = cfg.links.mavlink.model()
    latency, before_start = LatencyWindow(), LatencyWindow()

    def record(value: float) -> None:
        flying = clock() >= 0.0
        (latency if flying else before_start).add(value)
        on_latency(value, flying)

    transport = Transport(
        link.socket,
        peer,
        clock,
        record,
        out_line=make_line(mav, cfg.links.rng("mavlink", agent, 0)),
        in_line=make_line(mav, cfg.links.rng("mavlink", agent, 1)),
        learn_peer=peer is None,  # udpin: answer whoever talks
    )
    link.use_transport(transport)
    return Vehicle(
        agent=agent,
        link=link,
        transport=transport,
        watchdog=CommandWatchdog(watchdog),
        commands=make_line(cfg.links.command.model(), cfg.links.rng("command", agent)),
        latency=latency,
        latency_before_start=before_start,
    )

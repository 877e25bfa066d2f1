"""One typed configuration for a deployment, read from TOML by every process.

A tree of frozen dataclasses checked by :mod:`deploy.base.typed_config`: unknown keys, wrong
types and failed checks raise :class:`ConfigError` naming the dotted key, the value and what
was expected; checks spanning several fields are a class's ``_issues``.  Units: lengths [m]
(world frame), times [s], rates [Hz], angles [rad].  Every key, its default and what it does:
the commented ``deploy/fleets/default.toml``.
"""

from __future__ import annotations

import importlib.resources
import tomllib
import types
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field, fields
from os import PathLike
from typing import Any, Literal

import numpy as np

from agent.core.params import RuleCParams
from deploy.base.link_config import LINK_NAMES, LinkSection, LinksSection
from deploy.base.starts import off_circle_positions
from deploy.base.typed_config import (
    NAME,
    PROBABILITY,
    ConfigError,
    Issue,
    apply_override,
    between,
    build,
    dump_table,
    ge,
    gt,
    lt,
    matches,
    parse_override,
    setting,
)
from deploy.base.vehicle_config import MulticopterSection, WindSection, start_issues

__all__ = ["LINK_NAMES", "ConfigError", "LinkSection", "LinksSection", "parse_override"]

# --------------------------------------------------------------------------- schema


@dataclass(frozen=True, slots=True)
class RuleA:
    """Parameters of Rule A, eqs. (21)-(27)."""

    lambda_sigma: float = setting(0.68, check=(gt(0),))  # decay rate of varsigma_i, eq. (23)
    sigma0: float = setting(10.0, check=(gt(0),))  # varsigma_{i,0}, eq. (23)
    eta0: float = setting(2.12, check=(gt(0),))  # eta_0, eqs. (25)-(26)
    reading: Literal["bound", "literal"] = "bound"  # how eq. (22) is read


@dataclass(frozen=True, slots=True)
class FleetSection:
    """The fleet and the control law (8): gains kappa, alpha [1/s]; d_star = D* [m]."""

    name: str = setting("demo", check=(NAME,))  # Zenoh key prefix circumnav/<name>
    n: int = setting(5, check=(ge(2),))
    d_star: float = setting(1.0, check=(gt(0),))
    kappa: float = setting(0.2, check=(gt(0),))
    alpha: float = setting(0.4, check=(gt(0),))
    rule: Literal["A", "B", "C"] = "B"
    min_dwell_s: float = setting(0.001, check=(gt(0),))  # between two accesses of one agent
    min_separation: float = setting(0.15, check=(ge(0), lt(1)))  # of 2pi/n; not the paper
    fresh_bearing: Literal["auto", "on", "off"] = "on"  # a bearing per access; not the paper

    @property
    def fresh_bearing_on(self) -> bool:
        """Whether the agents measure a bearing at every access (``fresh_bearing`` resolved)."""
        return self.fresh_bearing == "on" or (self.fresh_bearing == "auto" and self.n % 2 == 0)

    rule_a: RuleA = field(default_factory=RuleA)
    rule_c: Mapping[str, float] = setting(factory=lambda: types.MappingProxyType({}))

    def _issues(self) -> Iterator[Issue]:
        """Rule C's table holds fields of ``agent.core.params.RuleCParams``, checked by it."""
        names = [f.name for f in fields(RuleCParams)]
        for key, value in self.rule_c.items():
            if key not in names:
                yield Issue(f"rule_c.{key}", value, f"one of the keys {', '.join(names)}")
        if all(k in names for k in self.rule_c):
            try:
                RuleCParams(**dict(self.rule_c))
            except (TypeError, ValueError) as exc:
                key = str(exc).split(" ", 1)[0]
                bad: Any = self.rule_c.get(key.removeprefix("rule_c."), "?")
                yield Issue(key, bad, str(exc).split(": ", 1)[-1].removeprefix("expected "))


@dataclass(frozen=True, slots=True)
class TargetSection:
    """Target position x [m; world frame]."""

    x: float = 0.0
    y: float = 0.0
    z: float = 1.0


@dataclass(frozen=True, slots=True)
class InitialSection:
    """Initial positions: random in an annulus [radius_min, radius_max] [m] around the target,
    or explicit ``positions`` [[x, y], ...] [m; world frame], one per agent."""

    seed: int = 1
    radius_min: float = setting(2.0, check=(gt(0),))
    radius_max: float = setting(3.0, check=(gt(0),))
    positions: tuple[tuple[float, float], ...] | None = None

    def _issues(self) -> Iterator[Issue]:
        if self.radius_max < self.radius_min:
            at_least = f"a number >= initial.radius_min ({self.radius_min})"
            yield Issue("radius_max", self.radius_max, at_least)

    def starts(self, n: int, target: tuple[float, float]) -> tuple[tuple[float, float], ...]:
        """y_i(0) of ``n`` agents [m; world frame]: ``positions``, or the simulator's seeded
        off-circle draw about ``target`` (:func:`~deploy.base.starts.off_circle_positions`)."""
        if self.positions is not None:
            return tuple((float(x), float(y)) for x, y in self.positions)
        rng = np.random.default_rng(self.seed)
        return off_circle_positions(rng, target, n, self.radius_min, self.radius_max)


URI = matches(r"(udpout|udpin):[^:\s]+:\d{1,5}", 'like "udpout:HOST:PORT" or "udpin:HOST:PORT"')


@dataclass(frozen=True, slots=True)
class RealVehicle:
    """A real MAVLink vehicle that replaces the emulated one of agent ``agent``; ``start``
    [m; world frame]: where it stands at t = 0, checked against the other agents' starts."""

    agent: int = setting(check=(ge(1),))
    uri: str = setting(check=(URI,))
    start: tuple[float, float] | None = None

    @property
    def endpoint(self) -> tuple[str, str, int]:
        """(mode, host, port) of ``uri``."""
        mode, host, port = self.uri.split(":")
        return mode, host, int(port)


VehicleModel = Literal["single_integrator", "second_order", "multicopter"]
WATCH_TELEMETRY_HZ = 10.0
"""LOCAL_POSITION_NED rate a radio asks for when it only watches the link with it [Hz]."""


@dataclass(frozen=True, slots=True)
class VehiclesSection:
    """Vehicles: time constant tau_v_s [s], a_max [m/s^2], v_max [m/s], altitude_m [m];
    emulated vehicle i listens on UDP port base_port + i - 1 on 127.0.0.1.  ``models``: a model
    per agent id overriding ``model``; ``multicopter``, ``wind``: that model's tables."""

    model: VehicleModel = "second_order"
    tau_v_s: float = setting(0.15, check=(gt(0),))
    a_max: float = setting(4.0, check=(gt(0),))
    v_max: float = setting(2.0, check=(gt(0),))
    altitude_m: float = setting(1.0, check=(gt(0),))
    pose_source: Literal["mocap", "telemetry"] = "mocap"
    base_port: int = setting(14540, check=(between(1024, 65535),))
    real: tuple[RealVehicle, ...] = ()
    local_position_hz: float = setting(0.0, check=(ge(0),))  # 0: see local_position_rate
    models: Mapping[str, VehicleModel] = setting(factory=lambda: types.MappingProxyType({}))
    multicopter: MulticopterSection = field(default_factory=MulticopterSection)
    wind: WindSection = field(default_factory=WindSection)
    start_separation_m: float = setting(0.5, check=(ge(0),))
    lag_compensation: Literal["model", "off"] = "model"  # agent/lead.py
    integrated_pose_s: float = setting(10.0, check=(ge(0),))  # agent/tracking.py; 0: off
    integrated_pose_max_m: float = setting(0.25, check=(gt(0),))
    tracking_integral_s: float = setting(1.0, check=(ge(0),))  # agent/tracking.py; 0: off

    def port(self, agent: int) -> int:
        """UDP port of emulated vehicle ``agent`` (1-based)."""
        return self.base_port + agent - 1

    def model_of(self, agent: int) -> str:
        """The dynamics model of emulated vehicle ``agent``: ``models`` or ``model``."""
        return self.models.get(str(agent), self.model)

    def local_position_rate(self, radio_mode: str) -> float:
        """The LOCAL_POSITION_NED rate a radio in ``radio_mode`` asks for: ``local_position_hz``,
        or by default 10 when it only watches the link (mocap poses, velocity commands), else
        0 (none asked: the vehicle's own rate)."""
        if self.local_position_hz > 0.0:
            return self.local_position_hz
        if self.pose_source == "mocap" and radio_mode == "velocity":
            return WATCH_TELEMETRY_HZ
        return 0.0


@dataclass(frozen=True, slots=True)
class RadioSection:
    """A radio bridge serving ``agents`` (1-based ids), sending setpoints at setpoint_rate_hz.
    ``mode``: the setpoints (docs/VEHICLES.md); "auto": "position_velocity" for a vehicle whose
    model (``vehicles.model_of``) is "multicopter", else "velocity"."""

    name: str = setting(check=(NAME,))
    agents: tuple[int, ...] = setting()
    setpoint_rate_hz: float = setting(20.0, check=(gt(2),))
    mode: Literal["auto", "velocity", "position", "position_velocity"] = "auto"


@dataclass(frozen=True, slots=True)
class Enabled:
    enabled: bool = False


_HOST_PORT = r"(\[[0-9A-Fa-f:.]+\]|[^:/\[\]\s]+):\d{1,5}"  # a bracketed IPv6 address or a name
LOCATOR = matches(rf"(tcp|udp|tls|quic)/{_HOST_PORT}", 'like "tcp/HOST:PORT"')
TCP_LOCATOR_OR_NONE = matches(rf"|tcp/{_HOST_PORT}", 'like "tcp/HOST:PORT", or "" for none')


@dataclass(frozen=True, slots=True)
class TlsSection:
    """TLS on every Zenoh link (the router listens on ``tls/`` at ``zenoh.router``'s address);
    ``mutual``: each client presents a certificate named after its identity."""

    enabled: bool = False
    mutual: bool = True


@dataclass(frozen=True, slots=True)
class QosSection:
    """Zenoh's latency controls of the hot publishers (poses, commands, the access channel;
    :mod:`deploy.base.qos`).  ``express``: send at once, unbatched (needs ``zenoh.runtime =
    "pools"``); ``drop_poses``: a pose meeting a congested link is dropped rather than block
    the world (commands and accesses always block).  The defaults are Zenoh's own."""

    express: bool = False
    priority: Literal[
        "real_time",
        "interactive_high",
        "interactive_low",
        "data_high",
        "data",
        "data_low",
        "background",
    ] = "data"
    drop_poses: bool = True


@dataclass(frozen=True, slots=True)
class ZenohSection:
    router: str = setting("tcp/127.0.0.1:7447", check=(LOCATOR,))
    tls: TlsSection = field(default_factory=TlsSection)
    auth: Enabled = field(default_factory=lambda: Enabled(True))  # docs/SECURITY.md
    runtime: Literal["single", "pools"] = "single"  # deploy.base.zenoh_runtime
    qos: QosSection = field(default_factory=QosSection)

    @property
    def router_endpoint(self) -> tuple[str, int]:
        """(host, port) of ``router``."""
        return host_port(self.router)

    def _issues(self) -> Iterator[Issue]:
        if self.qos.express and self.runtime == "single":
            yield Issue(
                "qos.express",
                True,
                'false with zenoh.runtime = "single" (Zenoh loses express messages through a '
                'router when its runtimes share one thread); or set zenoh.runtime = "pools"',
            )


def secured_locator(locator: str, tls: bool) -> str:
    """``locator`` moved from ``tcp/`` to ``tls/`` when ``tls``; "" stays "" (no listener)."""
    if tls and locator.startswith("tcp/"):
        return "tls/" + locator.removeprefix("tcp/")
    return locator


def host_port(locator: str) -> tuple[str, int]:
    """(host, port) of a locator ``proto/HOST:PORT``."""
    host, port = locator.split("/", 1)[1].rsplit(":", 1)
    return host.strip("[]"), int(port)


@dataclass(frozen=True, slots=True)
class RatesSection:
    """Loop rates [Hz]."""

    world_hz: float = setting(200.0, check=(ge(200),))
    mocap_hz: float = setting(100.0, check=(gt(0),))
    control_hz: float = setting(50.0, check=(gt(0),))
    telemetry_hz: float = setting(10.0, check=(gt(0),))
    agent_pose_hz: float = setting(0.0, check=(ge(0),))
    """Poses per second each agent takes: 0 = every frame, else ``mocap_hz`` / k for a whole
    k (the router's downsampling passes every k-th frame to every subscriber)."""

    @property
    def pose_every(self) -> int:
        """k: the agents take every k-th mocap frame."""
        return 1 if self.agent_pose_hz == 0 else round(self.mocap_hz / self.agent_pose_hz)

    @property
    def agent_pose_period(self) -> float:
        """The period of the poses an agent receives [s]."""
        return self.pose_every / self.mocap_hz

    def _issues(self) -> Iterator[Issue]:
        if self.agent_pose_hz > 0:
            k = self.mocap_hz / self.agent_pose_hz
            if k < 1 or abs(k - round(k)) > 1e-9:
                whole = f"0 (every frame) or mocap_hz = {self.mocap_hz:g} divided by a whole number"
                yield Issue("agent_pose_hz", self.agent_pose_hz, whole)
                return
        pose_hz = 1.0 / self.agent_pose_period
        if self.control_hz >= pose_hz:
            below = (
                f"a rate below the agents' poses ({pose_hz:g}/s): the commands' timer covers "
                "missing poses and would otherwise race the poses"
            )
            yield Issue("control_hz", self.control_hz, below)


@dataclass(frozen=True, slots=True)
class SensorsSection:
    bearing_noise_std_rad: float = setting(0.0, check=(ge(0),))
    mocap_noise_std_m: float = setting(0.0, check=(ge(0),))
    mocap_latency_s: float = setting(0.0, check=(ge(0),))
    mocap_dropout_p: float = setting(0.0, check=(PROBABILITY,))


@dataclass(frozen=True, slots=True)
class CloudSection:
    """The cloud repository: database file, request timeout [s], retry policy and backoff [s]."""

    db: str = "cloud.sqlite"
    durability: Literal["process", "power"] = "process"  # survive a SIGKILL / a power cut
    listen: str = setting("tcp/127.0.0.1:7448", check=(TCP_LOCATOR_OR_NONE,))  # "": via router
    request_timeout_s: float = setting(0.25, check=(gt(0),))
    retry_policy: Literal["retry", "skip"] = "retry"
    retry_backoff_s: tuple[float, ...] = setting((0.05, 0.1, 0.2, 0.4, 0.8), each=(gt(0),))
    request_copies: int = setting(4, check=(ge(1),))  # while one went unanswered lately
    loss_memory_s: float = setting(10.0, check=(gt(0),))

    def _issues(self) -> Iterator[Issue]:
        if self.retry_policy == "retry" and not self.retry_backoff_s:
            non_empty = 'a non-empty array of numbers > 0 when retry_policy = "retry"'
            yield Issue("retry_backoff_s", self.retry_backoff_s, non_empty)


@dataclass(frozen=True, slots=True)
class ClockSection:
    """Each agent synchronises its mission clock to the world's (agent/clock_sync.py)."""

    sync: bool = True
    samples: int = setting(16, check=(ge(1),))
    max_rtt_s: float = setting(0.02, check=(gt(0),))
    resync_s: float = setting(2.0, check=(ge(0),))
    slew_rate: float = setting(0.002, check=(gt(0), lt(0.1)))


@dataclass(frozen=True, slots=True)
class SchedSection:
    """SCHED_FIFO priority of the world and the radio bridges (0: the normal scheduler;
    :mod:`deploy.base.realtime`)."""

    fifo_priority: int = setting(10, check=(between(0, 99),))


@dataclass(frozen=True, slots=True)
class SimSection:
    """What ``circumnav sim run`` simulates (``up`` ignores it).  ``mode``: "planar" starts at
    ``[initial]``, "circle" on the circle of radius D* (Section VII-A), numbered
    counterclockwise unless ``unsorted``; ``horizon_s``: T (absent: ``run.duration_s``);
    ``download_age_s``: downloads return the row held that long before.  Start-up: ``t0``
    "snapshot" (all rows written before any read) or "sequential"; ``first_accesses`` "in_turn"
    or "at_once"; ``t0_omega``: the snapshot rows' ω, κα or κ(α + β_j(0))."""

    mode: Literal["planar", "circle"] = "planar"
    unsorted: bool = False
    horizon_s: float | None = setting(None, check=(gt(0),))
    download_age_s: float = setting(0.0, check=(ge(0),))
    t0: Literal["snapshot", "sequential"] = "snapshot"
    first_accesses: Literal["in_turn", "at_once"] = "in_turn"
    t0_omega: Literal["alpha", "alpha_beta"] = "alpha"


@dataclass(frozen=True, slots=True)
class SupervisionSection:
    """How ``circumnav up`` restarts a process that dies (``restart = false``: the first
    death of a role is reported and the run goes on without it)."""

    restart: bool = True
    backoff_s: float = setting(0.5, check=(gt(0),))
    backoff_max_s: float = setting(8.0, check=(gt(0),))
    max_restarts_per_min: int = setting(5, check=(ge(1),))


@dataclass(frozen=True, slots=True)
class MembershipSection:
    """Which agents form the ring (:mod:`agent.core.membership`, not the paper): the cloud takes
    an agent whose liveliness is gone longer than ``grace_s`` [s] off the ring, and lets one
    that comes back in again; ``enabled = false`` keeps the paper's ring of all fleet.n."""

    enabled: bool = True
    grace_s: float = setting(3.0, check=(gt(0),))


@dataclass(frozen=True, slots=True)
class PlausibilitySection:
    """Checks at every boundary (:mod:`deploy.base.plausibility`; a refusal is counted, never
    silent)."""

    max_skew_s: float = setting(0.5, check=(gt(0),))
    speed_margin: float = setting(0.5, check=(ge(0),))


@dataclass(frozen=True, slots=True)
class RunSection:
    duration_s: float = setting(120.0, check=(gt(0),))
    out_dir: str = "runs"


_LOCAL_HOSTS = {"127.0.0.1", "localhost", "0.0.0.0", "::1", "::"}


@dataclass(frozen=True, slots=True)
class DeployConfig:
    """A whole deployment. With no ``[[radios]]``, one radio "radio0" serves all agents."""

    fleet: FleetSection = field(default_factory=FleetSection)
    target: TargetSection = field(default_factory=TargetSection)
    initial: InitialSection = field(default_factory=InitialSection)
    vehicles: VehiclesSection = field(default_factory=VehiclesSection)
    radios: tuple[RadioSection, ...] = ()
    zenoh: ZenohSection = field(default_factory=ZenohSection)
    rates: RatesSection = field(default_factory=RatesSection)
    sensors: SensorsSection = field(default_factory=SensorsSection)
    cloud: CloudSection = field(default_factory=CloudSection)
    links: LinksSection = field(default_factory=LinksSection)
    clock: ClockSection = field(default_factory=ClockSection)
    sched: SchedSection = field(default_factory=SchedSection)
    run: RunSection = field(default_factory=RunSection)
    sim: SimSection = field(default_factory=SimSection)
    supervision: SupervisionSection = field(default_factory=SupervisionSection)
    membership: MembershipSection = field(default_factory=MembershipSection)
    plausibility: PlausibilitySection = field(default_factory=PlausibilitySection)

    def __post_init__(self) -> None:
        if not self.radios:
            agents = tuple(range(1, self.fleet.n + 1))
            object.__setattr__(self, "radios", (RadioSection(name="radio0", agents=agents),))

    def setpoint_mode(self, agent: int) -> str:
        """The setpoints agent ``agent``'s radio sends ("auto" resolved; see RadioSection)."""
        mode = next((r.mode for r in self.radios if agent in r.agents), "auto")
        if mode != "auto":
            return mode
        multicopter = self.vehicles.model_of(agent) == "multicopter"
        return "position_velocity" if multicopter else "velocity"

    @property
    def key_prefix(self) -> str:
        return f"circumnav/{self.fleet.name}"

    @property
    def cloud_direct(self) -> str:
        """The direct agent<->cloud link's endpoint (``tls/`` with TLS), "" without one."""
        return secured_locator(self.cloud.listen, self.zenoh.tls.enabled)

    def _issues(self) -> Iterator[Issue]:
        n = self.fleet.n
        pos = self.initial.positions
        if pos is not None and len(pos) != n:
            yield Issue("initial.positions", pos, f"an array of fleet.n = {n} [x, y] pairs")
        yield from self._radio_issues(n)
        yield from self._vehicle_issues(n)
        yield from self._port_issues(n)

    def _radio_issues(self, n: int) -> Iterator[Issue]:
        names: dict[str, int] = {}
        owner: dict[int, int] = {}
        for k, radio in enumerate(self.radios):
            key, agents = f"radios[{k}]", radio.agents
            if radio.name in names:
                used = f"a name not already used by radios[{names[radio.name]}]"
                yield Issue(f"{key}.name", radio.name, used)
            names[radio.name] = k
            for a in agents:
                if not 1 <= a <= n:
                    yield Issue(f"{key}.agents", agents, f"agent ids in 1..fleet.n = {n} (got {a})")
                if a in owner:
                    served = f"agents not already served by radios[{owner[a]}] (agent {a})"
                    yield Issue(f"{key}.agents", agents, served)
                owner[a] = k
        missing = [a for a in range(1, n + 1) if a not in owner]
        if missing:
            partition = f"agent lists that partition 1..{n} (no radio serves {missing})"
            yield Issue("radios", [r.agents for r in self.radios], partition)

    def _vehicle_issues(self, n: int) -> Iterator[Issue]:
        seen: dict[int, int] = {}
        for k, real in enumerate(self.vehicles.real):
            key = f"vehicles.real[{k}].agent"
            if real.agent > n:
                yield Issue(key, real.agent, f"an agent id in 1..fleet.n = {n}")
            if real.agent in seen:
                given = f"an agent not already given by vehicles.real[{seen[real.agent]}]"
                yield Issue(key, real.agent, given)
            seen[real.agent] = k
        for agent, model in self.vehicles.models.items():
            if not agent.isdigit() or not 1 <= int(agent) <= n or int(agent) in seen:
                ids = f"a key that is the id of an emulated vehicle's agent in 1..fleet.n = {n}"
                yield Issue(f"vehicles.models.{agent}", model, ids)
        yield from start_issues(self, n)  # real vehicles' starts apart from the others'

    def _port_issues(self, n: int) -> Iterator[Issue]:
        """Local UDP/TCP ports (and real-vehicle endpoints) must not collide."""
        base = self.vehicles.base_port
        if base + n - 1 > 65535:
            fits = f"an integer <= {65536 - n} so that vehicle {n} gets a port <= 65535"
            yield Issue("vehicles.base_port", base, fits)
        used: dict[tuple[str, int], str] = {}

        def claim(key: str, value: Any, host: str, port: int, who: str = "") -> Iterator[Issue]:
            where = ("local" if host in _LOCAL_HOSTS else host, port)
            what = f"{who or key} port {port}"
            if where in used:
                yield Issue(key, value, f"a port not already used by {used[where]} ({what})")
            used.setdefault(where, what)

        yield from claim("zenoh.router", self.zenoh.router, *self.zenoh.router_endpoint)
        if self.cloud.listen:
            yield from claim("cloud.listen", self.cloud.listen, *host_port(self.cloud.listen))
        for k, r in enumerate(self.vehicles.real):
            _, host, port = r.endpoint
            yield from claim(f"vehicles.real[{k}].uri", r.uri, host, port, f"vehicles.real[{k}]")
        real = {r.agent for r in self.vehicles.real}
        for i in (i for i in range(1, n + 1) if i not in real):
            yield from claim("vehicles.base_port", base, "127.0.0.1", base + i - 1, f"vehicle {i}")


# --------------------------------------------------------------------------- loading


def parse_config(
    text: str, overrides: Mapping[str, str] | None = None, source: str = "<string>"
) -> DeployConfig:
    """A validated configuration from TOML ``text`` plus dotted-key ``overrides``."""
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{source}: not valid TOML: {exc}") from None
    for key, value in (overrides or {}).items():
        apply_override(raw, key, value)
    return build(DeployConfig, raw)


def load_config(
    path: str | PathLike[str] | None = None, overrides: Mapping[str, str] | None = None
) -> DeployConfig:
    """Load ``path`` (None: the embedded default fleet) and apply ``overrides``."""
    if path is None:
        default = importlib.resources.files("deploy") / "fleets/default.toml"
        return parse_config(default.read_text("utf-8"), overrides, "deploy/fleets/default.toml")
    with open(path, encoding="utf-8") as fh:
        return parse_config(fh.read(), overrides, str(path))


def dump_config(cfg: DeployConfig) -> str:
    """``cfg`` as TOML that :func:`parse_config` reads back to an equal configuration."""
    out = ["# circumnav deployment configuration (written by deploy.base.config.dump_config)"]
    dump_table(cfg, "", out)
    return "\n".join(out) + "\n"


def initial_positions(cfg: DeployConfig) -> tuple[tuple[float, float], ...]:
    """y_i(0) [m; world frame] of the fleet ``cfg`` (:meth:`InitialSection.starts`)."""
    return cfg.initial.starts(cfg.fleet.n, (cfg.target.x, cfg.target.y))

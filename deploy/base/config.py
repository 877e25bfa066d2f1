"""One typed configuration for a deployment, read from TOML by every process.

The schema is a tree of frozen dataclasses checked by the generic loader of
:mod:`deploy.base.typed_config`: unknown keys, wrong types and failed checks raise
:class:`ConfigError` naming the dotted key, the value and what was expected, e.g.
``fleet.kappa = -1.0: expected a number > 0``. Checks that span several fields live in a
class's ``_issues`` method and are reported the same way.

Units: lengths [m] in the world frame (ENU-planar, see the README), times [s], rates [Hz],
angles [rad].
"""

from __future__ import annotations

import importlib.resources
import tomllib
import types
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from os import PathLike
from typing import Any, Literal

from deploy.base.link_config import LINK_NAMES, LinkSection, LinksSection
from deploy.base.overrides import apply_override, parse_override
from deploy.base.typed_config import (
    NAME,
    PROBABILITY,
    ConfigError,
    Issue,
    between,
    build,
    dump_table,
    ge,
    gt,
    lt,
    matches,
    setting,
)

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
    # shortest interval between two accesses of one agent [s]; it binds where a rule asks
    # for less: Rule B at β̂ = 0, and Rule A at larger N (at N = 20 its shortest interval is
    # 0.28 ms, so the default 1 ms changes Rule A there; `circumnav sim compare --suite`)
    min_dwell_s: float = setting(0.001, check=(gt(0),))
    # safety layer (not the paper; 0 turns it off): hold while closer to the neighbour than
    # this fraction of the formation's spacing 2pi/n, and stop behind a gone neighbour
    min_separation: float = setting(0.15, check=(ge(0), lt(1)))
    # not the paper: measure the bearing at every cloud access, so that the rows carry measured
    # bearings and an agent cannot pass its neighbour on the way in (docs/REPRODUCTION.md).
    # "on" (default): every n (without it a ring that winds up forms the star polygon
    # 2πm/N, not the mission's polygon); "auto": on for an even n only, where a wound ring
    # puts two vehicles on one point; "off": the paper
    fresh_bearing: Literal["auto", "on", "off"] = "on"

    @property
    def fresh_bearing_on(self) -> bool:
        """Whether the agents measure a bearing at every access (``fresh_bearing`` resolved)."""
        return self.fresh_bearing == "on" or (self.fresh_bearing == "auto" and self.n % 2 == 0)

    rule_a: RuleA = field(default_factory=RuleA)
    rule_c: Mapping[str, float] = setting(factory=lambda: types.MappingProxyType({}))

    def _issues(self) -> Iterator[Issue]:
        """Rule C's table holds the fields of ``agent.core.params.RuleCParams`` (docs/RULES.md),
        and the core's own checks apply to the values."""
        import dataclasses as dc

        from agent.core.params import RuleCParams

        names = [f.name for f in dc.fields(RuleCParams)]
        for key, value in self.rule_c.items():
            if key not in names:
                yield Issue(f"rule_c.{key}", value, f"one of the keys {', '.join(names)}")
        if all(k in names for k in self.rule_c):
            try:
                RuleCParams(**dict(self.rule_c))
            except (TypeError, ValueError) as exc:
                key = str(exc).split(" ", 1)[0]
                yield Issue(
                    key,
                    self.rule_c.get(key.removeprefix("rule_c."), "?"),
                    str(exc).split(": ", 1)[-1].removeprefix("expected "),
                )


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
            yield Issue(
                "radius_max", self.radius_max, f"a number >= initial.radius_min ({self.radius_min})"
            )


URI = matches(r"(udpout|udpin):[^:\s]+:\d{1,5}", 'like "udpout:HOST:PORT" or "udpin:HOST:PORT"')


@dataclass(frozen=True, slots=True)
class RealVehicle:
    """A real MAVLink vehicle that replaces the emulated one of agent ``agent``."""

    agent: int = setting(check=(ge(1),))
    uri: str = setting(check=(URI,))

    @property
    def endpoint(self) -> tuple[str, str, int]:
        """(mode, host, port) of ``uri``."""
        mode, host, port = self.uri.split(":")
        return mode, host, int(port)


WATCH_TELEMETRY_HZ = 10.0
"""LOCAL_POSITION_NED rate a radio asks for when it only watches the link with it [Hz]."""


@dataclass(frozen=True, slots=True)
class VehiclesSection:
    """Vehicles: time constant tau_v_s [s], a_max [m/s^2], v_max [m/s], altitude_m [m];
    emulated vehicle i listens on UDP port base_port + i - 1 on 127.0.0.1."""

    model: Literal["single_integrator", "second_order"] = "second_order"
    tau_v_s: float = setting(0.15, check=(gt(0),))
    a_max: float = setting(4.0, check=(gt(0),))
    v_max: float = setting(2.0, check=(gt(0),))
    altitude_m: float = setting(1.0, check=(gt(0),))
    pose_source: Literal["mocap", "telemetry"] = "mocap"
    base_port: int = setting(14540, check=(between(1024, 65535),))
    real: tuple[RealVehicle, ...] = ()
    # LOCAL_POSITION_NED/s the radios ask each vehicle for (MAV_CMD_SET_MESSAGE_INTERVAL);
    # 0: 10 when the poses come from the mocap and the radio commands velocities (it then
    # only watches the link), else the vehicle's own rate (the poses, or the position-mode
    # goals, follow it)
    local_position_hz: float = setting(0.0, check=(ge(0),))

    def port(self, agent: int) -> int:
        """UDP port of emulated vehicle ``agent`` (1-based)."""
        return self.base_port + agent - 1

    def local_position_rate(self, radio_mode: str) -> float:
        """The LOCAL_POSITION_NED rate a radio in ``radio_mode`` asks for (0: none asked)."""
        if self.local_position_hz > 0.0:
            return self.local_position_hz
        if self.pose_source == "mocap" and radio_mode == "velocity":
            return WATCH_TELEMETRY_HZ
        return 0.0


@dataclass(frozen=True, slots=True)
class RadioSection:
    """A radio bridge serving ``agents`` (1-based ids), sending setpoints at setpoint_rate_hz."""

    name: str = setting(check=(NAME,))
    agents: tuple[int, ...] = setting()
    setpoint_rate_hz: float = setting(20.0, check=(gt(2),))
    mode: Literal["velocity", "position"] = "velocity"


@dataclass(frozen=True, slots=True)
class Enabled:
    enabled: bool = False


LOCATOR = matches(
    r"(tcp|udp|tls|quic)/(\[[0-9A-Fa-f:.]+\]|[^:/\[\]\s]+):\d{1,5}", 'like "tcp/HOST:PORT"'
)
TCP_LOCATOR_OR_NONE = matches(
    r"|tcp/(\[[0-9A-Fa-f:.]+\]|[^:/\[\]\s]+):\d{1,5}", 'like "tcp/HOST:PORT", or "" for none'
)


@dataclass(frozen=True, slots=True)
class TlsSection:
    """TLS on every Zenoh link (see docs/SECURITY.md): the router then listens on ``tls/`` at
    the host and port of ``zenoh.router``.  ``mutual``: every client also presents a
    certificate whose common name is its identity, and the access-control rules check it."""

    enabled: bool = False
    mutual: bool = True


@dataclass(frozen=True, slots=True)
class QosSection:
    """Zenoh's own latency controls on the hot paths (poses world -> agents, velocity commands
    agents -> radios, the agents' access channel): :mod:`deploy.base.qos` declares those
    publishers with them.  ``express``: a message leaves at once instead of waiting to be
    batched with others; ``priority``: Zenoh's priority of those publishers
    (``real_time`` .. ``background``); ``drop_poses``: a pose that meets a congested link is
    dropped (congestion control DROP: the next pose supersedes it) instead of blocking the
    world; commands and accesses always block (BLOCK) rather than be lost.  Express needs
    Zenoh's own thread pools (``zenoh.runtime = "pools"``): with every runtime handed over to
    one thread (``"single"``), Zenoh 1.10 loses express messages that go through a router."""

    express: bool = False
    priority: Literal[
        "real_time", "interactive_high", "interactive_low", "data_high", "data", "data_low",
        "background",
    ] = "interactive_high"
    drop_poses: bool = True


@dataclass(frozen=True, slots=True)
class ZenohSection:
    router: str = setting("tcp/127.0.0.1:7447", check=(LOCATOR,))
    tls: TlsSection = field(default_factory=TlsSection)  # security: TLS fields (docs/SECURITY.md)
    # security: user/password per process identity plus access control (docs/SECURITY.md)
    auth: Enabled = field(default_factory=Enabled)
    # Zenoh's threads in every process: "single" = all of Zenoh's work on one thread, "pools" =
    # Zenoh's own pools; a ZENOH_RUNTIME in the environment wins
    runtime: Literal["single", "pools"] = "single"
    qos: QosSection = field(default_factory=QosSection)

    @property
    def router_endpoint(self) -> tuple[str, int]:
        """(host, port) of ``router``."""
        return _endpoint(self.router)

    def _issues(self) -> Iterator[Issue]:
        if self.qos.express and self.runtime == "single":
            yield Issue(
                "qos.express",
                True,
                'false with zenoh.runtime = "single" (Zenoh loses express messages through a '
                'router when its runtimes share one thread); or set zenoh.runtime = "pools"',
            )


def secured_locator(locator: str, tls: bool) -> str:
    """``locator`` as a deployment listens there: moved from ``tcp/`` to ``tls/`` with
    ``tls`` (``zenoh.tls.enabled``); "" stays "" (no listener)."""
    if tls and locator.startswith("tcp/"):
        return "tls/" + locator.removeprefix("tcp/")
    return locator


def _endpoint(locator: str) -> tuple[str, int]:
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
    """Poses per second each agent takes from the mocap stream: 0 = every frame
    (``mocap_hz``); otherwise ``mocap_hz`` / k for a whole k, and the router passes each
    vehicle's every k-th frame (Zenoh downsampling on its egress, :func:`pose_throttles`), so
    an agent wakes, and commands, k times less often. Every subscriber through the router
    sees the thinner stream."""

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
                yield Issue(
                    "agent_pose_hz",
                    self.agent_pose_hz,
                    f"0 (every frame) or mocap_hz = {self.mocap_hz:g} divided by a whole number",
                )
                return
        pose_hz = 1.0 / self.agent_pose_period
        if self.control_hz >= pose_hz:
            yield Issue(
                "control_hz",
                self.control_hz,
                f"a rate below the agents' poses ({pose_hz:g}/s): the commands' timer covers "
                "missing poses and would otherwise race the poses",
            )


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
    # where the cloud also listens for its access channel, and the agents connect for it: a
    # direct agent<->cloud link (no router hop). "" = through the router.
    # With zenoh.auth or zenoh.tls on, it is secured like the router (docs/SECURITY.md)
    listen: str = setting("tcp/127.0.0.1:7448", check=(TCP_LOCATOR_OR_NONE,))
    request_timeout_s: float = setting(0.25, check=(gt(0),))
    retry_policy: Literal["retry", "skip"] = "retry"
    retry_backoff_s: tuple[float, ...] = setting((0.05, 0.1, 0.2, 0.4, 0.8), each=(gt(0),))
    # copies of each download and upload sent at once while a cloud request has gone
    # unanswered within the last loss_memory_s (1: never duplicate); the first answer counts
    request_copies: int = setting(4, check=(ge(1),))
    loss_memory_s: float = setting(10.0, check=(gt(0),))

    @property
    def listen_endpoint(self) -> tuple[str, int] | None:
        """(host, port) of ``listen``, None without a direct link."""
        return _endpoint(self.listen) if self.listen else None

    def _issues(self) -> Iterator[Issue]:
        if self.retry_policy == "retry" and not self.retry_backoff_s:
            yield Issue(
                "retry_backoff_s",
                self.retry_backoff_s,
                'a non-empty array of numbers > 0 when retry_policy = "retry"',
            )


@dataclass(frozen=True, slots=True)
class ClockSection:
    """Each agent synchronises its mission clock to the world's (agent/clock_sync.py)."""

    sync: bool = True  # estimate the offset to the world's clock before t = 0
    samples: int = setting(16, check=(ge(1),))  # round trips; the fastest one is used
    max_rtt_s: float = setting(0.02, check=(gt(0),))  # a slower round trip is not trusted
    # in flight (with sync): one more round trip every resync_s (0: none), the offset slewed
    # towards the fastest of the recent ones at most slew_rate seconds per second
    resync_s: float = setting(2.0, check=(ge(0),))
    slew_rate: float = setting(0.002, check=(gt(0), lt(0.1)))


@dataclass(frozen=True, slots=True)
class SchedSection:
    """How the relays on every pose's way to its setpoint (the world, the radio bridges) are
    scheduled (deploy/base/realtime.py)."""

    # SCHED_FIFO priority of the world and the radio bridges, 1..99; 0: the normal scheduler.
    # Without the right to it (CAP_SYS_NICE) they warn and run under the normal one.
    fifo_priority: int = setting(10, check=(between(0, 99),))


@dataclass(frozen=True, slots=True)
class SimSection:
    """What ``circumnav sim run`` simulates of this fleet (the processes of ``circumnav up``
    ignore it); the fleet, its gains and rule, the target and the starts are the sections
    ``up`` flies.  ``mode``: "planar" starts where ``[initial]`` puts the vehicles (as ``up``
    does), "circle" on the circle of radius D* with angles drawn from ``initial.seed``
    (Section VII-A), numbered counterclockwise unless ``unsorted``.  ``horizon_s``: T [s]
    (absent: ``run.duration_s``).  ``download_age_s``: every download returns the row the
    cloud held that long before [s].  The start-up convention (docs/REPRODUCTION.md): ``t0``
    "snapshot" (every agent writes its row before any reads) or "sequential" (the cloud starts
    empty); ``first_accesses`` at t = 0 "in_turn" (index order, each reading the uploads
    before it) or "at_once" (all reading the cloud as it was); ``t0_omega``: the ω of the
    snapshot rows, "alpha" (κα) or "alpha_beta" (κ(α + β_j(0)))."""

    mode: Literal["planar", "circle"] = "planar"
    unsorted: bool = False
    horizon_s: float | None = setting(None, check=(gt(0),))
    download_age_s: float = setting(0.0, check=(ge(0),))
    t0: Literal["snapshot", "sequential"] = "snapshot"
    first_accesses: Literal["in_turn", "at_once"] = "in_turn"
    t0_omega: Literal["alpha", "alpha_beta"] = "alpha"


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

    def __post_init__(self) -> None:
        if not self.radios:
            agents = tuple(range(1, self.fleet.n + 1))
            object.__setattr__(self, "radios", (RadioSection(name="radio0", agents=agents),))

    @property
    def key_prefix(self) -> str:
        """Zenoh key prefix of this deployment."""
        return f"circumnav/{self.fleet.name}"

    @property
    def cloud_direct(self) -> str:
        """The endpoint of the direct agent<->cloud link, or "" when the agents' access
        channel goes through the router: ``cloud.listen``, moved to ``tls/`` when
        ``zenoh.tls.enabled`` (the link is then secured like the router, docs/SECURITY.md)."""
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
            if radio.name in names:
                yield Issue(
                    f"radios[{k}].name",
                    radio.name,
                    f"a name not already used by radios[{names[radio.name]}]",
                )
            names[radio.name] = k
            for a in radio.agents:
                if not 1 <= a <= n:
                    yield Issue(
                        f"radios[{k}].agents",
                        radio.agents,
                        f"agent ids in 1..fleet.n = {n} (got {a})",
                    )
                if a in owner:
                    yield Issue(
                        f"radios[{k}].agents",
                        radio.agents,
                        f"agents not already served by radios[{owner[a]}] (agent {a})",
                    )
                owner[a] = k
        missing = [a for a in range(1, n + 1) if a not in owner]
        if missing:
            yield Issue(
                "radios",
                [r.agents for r in self.radios],
                f"agent lists that partition 1..{n} (no radio serves {missing})",
            )

    def _vehicle_issues(self, n: int) -> Iterator[Issue]:
        seen: dict[int, int] = {}
        for k, real in enumerate(self.vehicles.real):
            if real.agent > n:
                yield Issue(
                    f"vehicles.real[{k}].agent", real.agent, f"an agent id in 1..fleet.n = {n}"
                )
            if real.agent in seen:
                yield Issue(
                    f"vehicles.real[{k}].agent",
                    real.agent,
                    f"an agent not already given by vehicles.real[{seen[real.agent]}]",
                )
            seen[real.agent] = k

    def _port_issues(self, n: int) -> Iterator[Issue]:
        """Local UDP/TCP ports (and real-vehicle endpoints) must not collide."""
        base = self.vehicles.base_port
        if base + n - 1 > 65535:
            yield Issue(
                "vehicles.base_port",
                base,
                f"an integer <= {65536 - n} so that vehicle {n} gets a port <= 65535",
            )
        used: dict[tuple[str, int], str] = {}

        def claim(host: str, port: int, key: str, value: Any, what: str) -> Iterator[Issue]:
            where = ("local", port) if host in _LOCAL_HOSTS else (host, port)
            if where in used:
                yield Issue(key, value, f"a port not already used by {used[where]} ({what})")
            used.setdefault(where, what)

        host, port = self.zenoh.router_endpoint
        yield from claim(host, port, "zenoh.router", self.zenoh.router, f"zenoh.router port {port}")
        if self.cloud.listen:
            host, port = _endpoint(self.cloud.listen)
            yield from claim(
                host, port, "cloud.listen", self.cloud.listen, f"cloud.listen port {port}"
            )
        real = {r.agent for r in self.vehicles.real}
        for k, r in enumerate(self.vehicles.real):
            _, rhost, rport = r.endpoint
            yield from claim(
                rhost, rport, f"vehicles.real[{k}].uri", r.uri, f"vehicles.real[{k}] port {rport}"
            )
        for i in range(1, n + 1):
            if i not in real:
                yield from claim(
                    "127.0.0.1",
                    base + i - 1,
                    "vehicles.base_port",
                    base,
                    f"vehicle {i} port {base + i - 1}",
                )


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


def default_config_text() -> str:
    """The embedded ``deploy/fleets/default.toml``."""
    return importlib.resources.files("deploy").joinpath("fleets/default.toml").read_text("utf-8")


def load_config(
    path: str | PathLike[str] | None = None, overrides: Mapping[str, str] | None = None
) -> DeployConfig:
    """Load ``path`` (None: the embedded default fleet) and apply ``overrides``."""
    if path is None:
        return parse_config(default_config_text(), overrides, "deploy/fleets/default.toml")
    with open(path, encoding="utf-8") as fh:
        return parse_config(fh.read(), overrides, str(path))


def dump_config(cfg: DeployConfig) -> str:
    """``cfg`` as TOML that :func:`parse_config` reads back to an equal configuration."""
    out = ["# circumnav deployment configuration (written by deploy.base.config.dump_config)"]
    dump_table(cfg, "", out)
    return "\n".join(out) + "\n"

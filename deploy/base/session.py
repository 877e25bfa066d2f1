"""What every process of a deployment shares: Zenoh session set-up, the common command-line
options, the mission clock, and the one mapping from the typed config to the core's
parameters and starts (also used by the simulator)."""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import signal
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Final

from agent.core.params import ControlParams, RuleAParams, RuleCParams
from deploy.base.config import ConfigError, DeployConfig, load_config, parse_override


def _zenoh_config(mode: str, inserts: dict[str, Any]) -> Any:
    import zenoh

    conf = zenoh.Config()
    for key, value in {"mode": mode, "scouting/multicast/enabled": False, **inserts}.items():
        conf.insert_json5(key, json.dumps(value))
    return conf


def client_config(connect: Sequence[str], security: tuple[Path | None, str] | None = None) -> Any:
    """Zenoh client configuration: connect to ``connect``, multicast scouting off; with
    ``security`` = (secrets folder, identity), log in as that identity (a folder of None,
    as ``Fleet.secrets`` of an unsecured fleet: no credentials)."""
    inserts: dict[str, Any] = {"connect/endpoints": list(connect)}
    secrets_dir, identity = security or (None, "")
    if secrets_dir is not None:
        from deploy.base.security import client_extras, load_credentials

        inserts |= client_extras(load_credentials(secrets_dir), identity)
    return _zenoh_config("client", inserts)


def cloud_link_config(
    endpoints: Sequence[str], security: tuple[Path | None, str] | None = None
) -> Any:
    """:func:`client_config` for the cloud's direct link, reconnecting quickly: a restarted
    cloud is found within 0.5 s."""
    conf = client_config(endpoints, security)
    retry = {"period_init_ms": 100, "period_max_ms": 500, "period_increase_factor": 1.5}
    conf.insert_json5("connect/retry", json.dumps(retry))
    return conf


class GcPauses:
    """How long the garbage collector stops this process: :meth:`start` freezes the start-up
    heap (never walked again) and times every later pass."""

    def __init__(self) -> None:
        self.count = [0, 0, 0]
        self.max_s = [0.0, 0.0, 0.0]
        self.total_s = 0.0
        self._t = 0.0

    def start(self) -> None:
        import gc

        gc.collect()
        gc.freeze()
        gc.callbacks.append(self._on_gc)

    def _on_gc(self, phase: str, info: dict[str, int]) -> None:
        if phase == "start":
            self._t = time.perf_counter()
            return
        took, g = time.perf_counter() - self._t, info["generation"]
        self.count[g] += 1
        self.max_s[g] = max(self.max_s[g], took)
        self.total_s += took

    def as_dict(self) -> dict[str, float | int]:
        """Passes per generation and the longest of each [ms], and the total [ms]."""
        out: dict[str, float | int] = {"total_ms": round(1e3 * self.total_s, 3)}
        for g in range(3):
            out[f"gen{g}_count"] = self.count[g]
            out[f"gen{g}_max_ms"] = round(1e3 * self.max_s[g], 3)
        return out


def open_session(conf: Any, timeout: float) -> Any:
    """Open a session, retrying for ``timeout`` [s] (a client fails at once without a router)."""
    import zenoh

    from deploy.base import zenoh_runtime

    zenoh_runtime.select()  # the default, unless the process chose (or was given) one
    deadline = time.monotonic() + timeout
    while True:
        try:
            return zenoh.open(conf)
        except zenoh.ZError:
            if time.monotonic() >= deadline:
                raise
            time.sleep(0.1)


def write_json(path: Path, data: Any, **dumps: Any) -> None:
    """``data`` as JSON to ``path``, written whole to a neighbour file, then renamed (a reader
    never sees half a file); ``dumps``: ``json.dumps``'s options."""
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(data, **dumps))
    os.replace(tmp, path)


def write_ready(path: Path | None, info: dict[str, Any]) -> None:
    """Atomically write the readiness file the launcher probes (if ``path``), and print the
    role's one ready line, e.g. ``agent ready: {"pid": 4711, "agent": 3}`` (``not ready``
    when ``info["ready"]`` is False: a radio that gave up)."""
    data = {"pid": os.getpid(), **info}
    if path is not None:
        write_json(path, data)
    state = "not ready" if info.get("ready", True) is False else "ready"
    with contextlib.suppress(OSError, ValueError):  # no stdout (closed, a terminal gone)
        print(f"{_role_name()} {state}: {json.dumps(data, default=str)}", flush=True)


def _role_name() -> str:
    """``agent`` for ``python -m agent``, ``router`` for ``python -m deploy.launch.router``,
    ``circumnav agent`` for ``circumnav agent``."""
    spec = getattr(sys.modules.get("__main__"), "__spec__", None)
    if spec is not None:
        return str(spec.name).removesuffix(".__main__").rpartition(".")[2]
    return " ".join([Path(sys.argv[0]).name, *sys.argv[1:2]])


def on_stop_signals(stop: Callable[[], None]) -> Callable[[], None]:
    """SIGINT and SIGTERM call ``stop`` (which must only set a flag: it runs in a signal
    handler) until the returned function restores the handlers there were before."""
    previous = {s: signal.signal(s, lambda *_: stop()) for s in (signal.SIGINT, signal.SIGTERM)}

    def restore() -> None:
        for s, handler in previous.items():
            signal.signal(s, handler)

    return restore


@dataclass(frozen=True, slots=True)
class MissionClock:
    """Mission time t [s] = wall clock - epoch + offset.  ``offset`` emulates a skewed clock."""

    epoch: float
    offset: float = 0.0

    def now(self) -> float:
        return time.time() - self.epoch + self.offset


CLOCK_STEP_S: Final = 0.002
"""How far the wall clock may move from a process's monotonic time base before the process
follows it [s]: above an NTP slew's drift, far below what breaks a fleet."""


CLOCK_READ_S: Final = 0.0005
"""The longest two monotonic readings may span the wall-clock reading between them for it to
count [s]: a preemption in between would look like a step."""


def read_clocks(wall: Callable[[], float]) -> tuple[float, float] | None:
    """(monotonic, wall) read as one instant: the wall clock paired with the midpoint of two
    monotonic readings, or None when those are over :data:`CLOCK_READ_S` apart."""
    before = time.monotonic()
    wall_now = wall()
    after = time.monotonic()
    if after - before > CLOCK_READ_S:
        return None
    return 0.5 * (before + after), wall_now


def clock_step(offset: float, mono_now: float, wall_now: float) -> float:
    """How far [s] ``wall_now`` has moved from the time base ``mono_now + offset`` (0 within
    :data:`CLOCK_STEP_S`): what to add to ``offset`` to follow it."""
    step = wall_now - (mono_now + offset)
    return step if abs(step) > CLOCK_STEP_S else 0.0


class FleetClock:
    """The mission time read through the monotonic clock (no jitter from wall-clock
    corrections), re-anchored when the two part by more than :data:`CLOCK_STEP_S`."""

    def __init__(self, mission: MissionClock) -> None:
        self.mission = mission
        self.offset = mission.now() - time.monotonic()
        self.steps = 0
        self.step_max = 0.0

    def __call__(self) -> float:
        pair = read_clocks(self.mission.now)
        if pair is None:  # preempted between the reads
            return time.monotonic() + self.offset
        mono, wall_now = pair
        step = clock_step(self.offset, mono, wall_now)
        if step:
            self.steps += 1
            self.step_max = max(self.step_max, abs(step))
            self.offset += step
        return mono + self.offset


def add_common_args(ap: argparse.ArgumentParser) -> None:
    add = ap.add_argument
    add("--config", type=Path, help="deployment TOML (default: embedded default)")
    set_help = "override a config key, e.g. --set fleet.kappa=0.3 (repeatable)"
    add("--set", action="append", default=[], metavar="KEY=VALUE", help=set_help)
    connect_help = "Zenoh router endpoint (default: zenoh.router of the config)"
    add("--connect", action="append", metavar="ENDPOINT", help=connect_help)
    add("--ready-file", type=Path, help="written once the process is serving")
    add("--epoch", type=float, help="wall-clock time [s since 1970] of t = 0 (default: now)")
    add("--run-dir", type=Path, default=Path("."), help="folder for the run's logs and recording")
    add("--recording-id", help="rerun recording id shared by the run's processes (default: none)")
    secrets_help = "the deployment's credentials folder (run-dir/secrets); default: none"
    add("--secrets", type=Path, metavar="DIR", help=secrets_help)


def config_from_args(args: argparse.Namespace) -> DeployConfig:
    """Load the config named by the common options; a bad config exits with status 2."""
    try:
        overrides = dict(parse_override(s) for s in args.set)
        cfg = load_config(args.config, overrides)
    except (ConfigError, OSError) as exc:
        print(f"config error: {exc}", file=sys.stderr)
        raise SystemExit(2) from None
    from deploy.base import zenoh_runtime

    zenoh_runtime.select(cfg.zenoh.runtime)  # the process's Zenoh threads, before a session
    return cfg


def connect_of(args: argparse.Namespace, cfg: DeployConfig) -> list[str]:
    from deploy.base.security import router_locator

    return list(args.connect) if args.connect else [router_locator(cfg)]


def security_of(args: argparse.Namespace, identity: str) -> tuple[Path, str] | None:
    """``client_config``'s ``security`` for this process: (--secrets, identity) or None."""
    return None if args.secrets is None else (args.secrets, identity)


def control_params(cfg: DeployConfig) -> ControlParams:
    f = cfg.fleet
    return ControlParams(
        n=f.n,
        d_star=f.d_star,
        kappa=f.kappa,
        alpha=f.alpha,
        rule=f.rule,
        rule_a=RuleAParams(**asdict(f.rule_a)),
        rule_c=RuleCParams(**dict(f.rule_c)),
        min_dwell=f.min_dwell_s,
        min_separation=f.min_separation * 2.0 * math.pi / f.n,
        fresh_bearing=f.fresh_bearing_on,
        timeout_policy=cfg.cloud.retry_policy,
        retry_backoff=cfg.cloud.retry_backoff_s or (0.05,),
    )


def direct(fn: Any) -> Any:
    """A non-blocking callback that Zenoh calls on its own thread (the default hands every
    message to a Python thread first)."""
    import zenoh

    return zenoh.handlers.Callback(fn, indirect=False)


def router_config(
    listen: Sequence[str], secrets: Path | None = None, throttles: Sequence[tuple[str, float]] = ()
) -> Any:
    """Router configuration listening on ``listen``; with ``secrets`` (:mod:`deploy.base.security`)
    its credentials, TLS and access control; with ``throttles`` Zenoh's egress downsampling, one
    rule per key (a rule throttles everything it matches together)."""
    inserts: dict[str, Any] = {"listen/endpoints": list(listen)}
    if throttles:
        rules = [{"key_expr": key, "freq": hz} for key, hz in throttles]
        inserts["downsampling"] = [{"flows": ["egress"], "messages": ["put"], "rules": rules}]
    if secrets is not None:  # security: the inserts deploy.base.security.make_credentials wrote
        from deploy.base.security import load_router_extras

        inserts |= load_router_extras(secrets)
    return _zenoh_config("router", inserts)

"""The run machinery: the scenarios' config, a side Zenoh session, the fleet runner."""

from __future__ import annotations

import contextlib
import json
import math
import os
import queue
import shutil
import signal
import sqlite3
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from agent.core.row import CloudRow
from deploy.base import wire, zenoh_runtime
from deploy.base.config import DeployConfig, load_config
from deploy.base.ports import fleet_ports, free_port
from deploy.faults import pauses, settings
from deploy.faults.analysis import AccessInfo, parse_access
from deploy.launch.observer import Observer
from deploy.launch.up import Fleet


def fault_config(seed: int, overrides: Mapping[str, str] | None = None) -> DeployConfig:
    """The suite's fleet on fresh loopback ports; ``seed`` seeds the start and every link."""
    n = settings.N
    values = {
        "fleet.n": str(n),
        "fleet.name": f"faults{free_port()}",
        **fleet_ports(n).overrides(),
        "initial.seed": str(seed),
        **{f"links.{name}.seed": str(seed) for name in settings.LINKS},
        **settings.BASE_OVERRIDES,
    }
    values.update(overrides or {})
    return load_config(None, values)


@dataclass(slots=True)
class Seen:
    """What the observer does not keep: access details, vehicle status, agent telemetry with
    arrival times [s], measurements ``(t, agent, detail)``, poses with z."""

    accesses: dict[int, list[AccessInfo]] = field(default_factory=dict)
    status: list[wire.VehicleStatus] = field(default_factory=list)
    telemetry: list[tuple[wire.AgentTelemetry, float]] = field(default_factory=list)
    measurements: list[tuple[float, int, str]] = field(default_factory=list)
    poses: dict[int, list[tuple[float, float, float, float]]] = field(default_factory=dict)
    taken: dict[int, list[float]] = field(default_factory=dict)  # pose stamps each agent got

    def on_event(self, e: wire.AgentEvent) -> None:
        if e.kind == "access" and (info := parse_access(e.t, e.detail)) is not None:
            self.accesses.setdefault(e.agent, []).append(info)
        elif e.kind == "measurement":
            self.measurements.append((e.t, e.agent, e.detail))


class Probe(Seen):
    """A second Zenoh session on ``fleet``, logged in as the observer, filling :class:`Seen`
    (full poses only if ``poses``); callbacks only enqueue the raw sample and its arrival time,
    :meth:`drain` decodes."""

    def __init__(self, fleet: Fleet, poses: bool = False) -> None:
        super().__init__()
        self.fleet, self.want_poses = fleet, poses
        self._inbox: queue.SimpleQueue[tuple[str, bytes, float]] = queue.SimpleQueue()
        self._session: Any = None
        self._subs: list[Any] = []

    def __enter__(self) -> Probe:
        from deploy.base.security import OBSERVER, router_locator
        from deploy.base.session import client_config, direct, open_session

        cfg = self.fleet.cfg
        zenoh_runtime.select(cfg.zenoh.runtime)
        conf = client_config([router_locator(cfg)], (self.fleet.secrets, OBSERVER))
        self._session = open_session(conf, 10.0)

        def sink(kind: str) -> Any:
            def cb(sample: Any) -> None:
                self._inbox.put((kind, sample.payload.to_bytes(), time.time()))

            return direct(cb)

        keys = {"event": wire.event_key, "status": wire.status_key, "telemetry": wire.telemetry_key}
        if self.want_poses:
            keys["pose"] = wire.pose_key
        self._subs = [
            self._session.declare_subscriber(key(cfg.key_prefix, "*"), sink(kind))
            for kind, key in keys.items()
        ]
        return self

    def __exit__(self, *exc: object) -> None:
        for s in self._subs:
            with contextlib.suppress(Exception):
                s.undeclare()
        if self._session is not None:
            self._session.close()
            self._session = None

    def drain(self) -> None:
        while True:
            try:
                kind, data, arrival = self._inbox.get_nowait()
            except queue.Empty:
                return
            with contextlib.suppress(wire.WireError):
                self._on(kind, data, arrival - self.fleet.epoch)

    def _on(self, kind: str, data: bytes, arrival: float) -> None:
        if kind == "event":
            self.on_event(wire.decode(data, wire.AgentEvent))
        elif kind == "status":
            self.status.append(wire.decode(data, wire.VehicleStatus))
        elif kind == "telemetry":
            self.telemetry.append((wire.decode(data, wire.AgentTelemetry), arrival))
        else:
            pose = wire.decode(data, wire.Pose)
            track = self.poses.setdefault(pose.agent, [])
            if not track or pose.t - track[-1][0] >= 0.02:
                track.append((pose.t, pose.x, pose.y, pose.z))


@dataclass(frozen=True, slots=True)
class Action:
    """Do ``do(fleet, record)`` at mission time ``t`` [s]; its start and end times are kept in
    ``record.marks[label]`` and ``record.marks[label + ".done"]``."""

    t: float
    label: str
    do: Callable[[Fleet, RunRecord], None]


@dataclass(slots=True)
class RunRecord:
    """What one fleet run left behind, for the checks."""

    name: str
    cfg: DeployConfig
    run_dir: Path
    observer: Observer
    probe: Seen  # a Probe in a process run
    offsets: dict[int, float] = field(default_factory=dict)
    marks: dict[str, float] = field(default_factory=dict)
    extras: dict[str, Any] = field(default_factory=dict)
    ends: dict[int, list[tuple[float, float]]] = field(default_factory=dict)
    pids: dict[str, int] = field(default_factory=dict)
    codes: dict[str, int | None] = field(default_factory=dict)
    processes: dict[str, Any] = field(default_factory=dict)
    rows: dict[int, CloudRow] = field(default_factory=dict)
    wall_s: float = 0.0

    @property
    def n(self) -> int:
        return self.cfg.fleet.n

    @property
    def target(self) -> tuple[float, float]:
        return (self.cfg.target.x, self.cfg.target.y)

    def series(self) -> list[tuple[float, list[float], list[float]]]:
        if "series" not in self.extras:
            self.extras["series"] = self.observer.series()
        return self.extras["series"]  # type: ignore[no-any-return]

    def accesses(self, until: float = math.inf) -> int:
        """Cloud accesses of the fleet up to mission time ``until``."""
        return sum(sum(t <= until for t in v) for v in self.observer.accesses.values())

    def agent_metrics(self, i: int) -> dict[str, Any]:
        return self.processes.get(f"agent-{i}", {})  # type: ignore[no-any-return]

    def events(self, agent: int, kind: str, prefix: str = "") -> list[float]:
        return [
            t
            for t, a, k, d in self.observer.events
            if a == agent and k == kind and d.startswith(prefix)
        ]


def read_rows(db: Path) -> dict[int, CloudRow]:
    """The rows of the cloud's SQLite file (read-only)."""
    if not db.exists():
        return {}
    with contextlib.closing(sqlite3.connect(f"file:{db}?mode=ro", uri=True)) as conn:
        cur = conn.execute("SELECT agent, tau, phi_x, phi_y, omega, tau_next FROM rows")
        return {a: CloudRow(a, tau, (px, py), om, tn) for a, tau, px, py, om, tn in cur}


def cloud_db(rec_or_fleet: RunRecord | Fleet) -> Path:
    db = Path(rec_or_fleet.cfg.cloud.db)
    return db if db.is_absolute() else rec_or_fleet.run_dir / db


def run_fleet(
    name: str,
    cfg: DeployConfig,
    out: Path,
    *,
    mission_s: float = settings.MISSION_S,
    actions: Sequence[Action] = (),
    poses: bool = False,
    make_fleet: Callable[..., Fleet] = Fleet,
    deaths_expected: bool = False,
) -> RunRecord:
    """Run the fleet ``cfg`` to mission time ``mission_s`` [s] with ``actions``.  Why the
    machine did not keep up, if it did not, is in ``extras["stall"]``; what the launcher's
    supervision saw in ``extras["supervision"]`` (a death is an exit code in ``codes`` unless
    ``deaths_expected``: the supervisor's restart must not hide a crash)."""
    run_dir = out / name
    shutil.rmtree(run_dir, ignore_errors=True)
    start, steal0 = time.monotonic(), steal_s()
    with make_fleet(cfg, run_dir, recording=False) as fleet:
        probe = Probe(fleet, poses)
        rec = RunRecord(name, cfg, run_dir, fleet.observer, probe)
        rec.extras["ready_at_s"] = fleet.ready_at_s
        with probe:
            _fly(fleet, rec, mission_s, sorted(actions, key=lambda a: a.t))
            rec.marks["stop"] = fleet.mission_time()
            rec.pids = {k: c.pid for k, c in fleet.sup.children.items()}
            rec.codes = fleet.stop()
            probe.drain()
        rec.processes = fleet.metrics(rec.codes)["processes"]
        rec.extras["supervision"] = fleet.watch.as_dict()
    for d in [] if deaths_expected else rec.extras["supervision"]["deaths"]:
        rec.codes[f"{d['role']} (died at t = {d['t']:.1f} s)"] = d["code"]
    rec.rows = read_rows(cloud_db(rec))
    for i in range(1, cfg.fleet.n + 1):  # the processes' clocks are the launcher's
        rec.ends.setdefault(i, []).append((rec.marks["stop"], math.inf))
    write_csv(rec)
    rec.wall_s = time.monotonic() - start
    if (steal := stolen_pct(steal0, steal_s(), rec.wall_s)) is not None:
        rec.extras["steal_pct"] = steal
    rec.extras["stall"] = machine_stall(rec)
    world = rec.processes.get("world", {}).get("main", {})
    facts = {k: rec.extras.get(k) for k in ("steal_pct", "ready_at_s", "stall")} | {"world": world}
    (rec.run_dir / "machine.json").write_text(json.dumps(facts, indent=1))
    return rec


def _fly(fleet: Fleet, rec: RunRecord, mission_s: float, todo: list[Action]) -> None:
    """Pump the fleet to ``mission_s``, doing each action at its time."""
    model = pauses.from_env()  # a starved machine on demand (``--pauses``)

    def pids() -> list[int]:
        return [c.pid for c in fleet.sup.children.values()]

    paused = None if model is None else pauses.Pauses(model, pids)
    with paused or contextlib.nullcontext():
        while (now := fleet.mission_time()) < mission_s:
            if todo and now >= todo[0].t:
                act = todo.pop(0)
                rec.marks[act.label] = fleet.mission_time()
                act.do(fleet, rec)
                rec.marks[act.label + ".done"] = fleet.mission_time()
                continue
            until = todo[0].t if todo else mission_s
            fleet.pump(max(0.0, min(0.1, until - now)))
            rec.probe.drain()
    if paused is not None:
        rec.extras["paused"] = paused.summary()


def wait_for_quiet(
    max_wait_s: float = settings.QUIET_WAIT_S,
    probe: Callable[[float], dict[str, Any]] | None = None,
    steal: Callable[[], float | None] = lambda: steal_s(),
) -> str:
    """Wait at most ``max_wait_s`` [s] until the machine is quiet (settings.QUIET_*); what it
    found.  ``probe``: the sleeping loop (default :func:`deploy.bench.common.machine_floor`);
    ``steal``: the CPU time stolen so far [CPU s]."""
    from deploy.bench.common import machine_floor

    measure = probe or machine_floor
    start = time.monotonic()
    while True:
        t0, s0 = time.monotonic(), steal()
        seen = measure(settings.QUIET_PROBE_S)
        stolen = stolen_pct(s0, steal(), time.monotonic() - t0)
        quiet = (
            seen["oversleep_p99_ms"] <= settings.QUIET_OVERSLEEP_P99_MS
            and seen["stalls_over_10ms"] == 0
            and (stolen is None or stolen < settings.QUIET_STEAL_PCT)
        )
        waited = time.monotonic() - start
        if quiet or waited >= max_wait_s:
            took = "" if stolen is None else f", the hypervisor took {stolen:.0f} %"
            return (
                f"{'quiet' if quiet else 'still busy'} after {waited:.0f} s (1 ms sleeps: "
                f"p99 oversleep {seen['oversleep_p99_ms']:.2f} ms, "
                f"{seen['stalls_over_10ms']} over 10 ms{took})"
            )


def steal_s() -> float | None:
    """CPU time the hypervisor has taken since boot [CPU s] (/proc/stat ``steal``), or None."""
    try:
        with open("/proc/stat") as f:
            fields = f.readline().split()
        return int(fields[8]) / os.sysconf("SC_CLK_TCK")
    except (OSError, IndexError, ValueError):
        return None


def stolen_pct(s0: float | None, s1: float | None, seconds: float) -> float | None:
    """The share of the CPUs [%] taken between two :func:`steal_s` readings ``seconds`` apart."""
    if s0 is None or s1 is None:
        return None
    return 100.0 * (s1 - s0) / (max(seconds, 1e-9) * (os.cpu_count() or 1))


def machine_stall(rec: RunRecord) -> str | None:
    """Why the run does not count as a quiet machine's, or None (:func:`starved`)."""
    world = rec.processes.get("world", {}).get("main", {})
    return starved(world, rec.extras.get("steal_pct"), rec.extras.get("ready_at_s", math.nan))


def starved(
    world: Mapping[str, Any], steal_pct: float | None, ready_at_s: float = math.nan
) -> str | None:
    """Why a run does not count as a quiet machine's, or None: the fleet's start-up did not keep
    up (all its processes ready only after t = 0, ``ready_at_s`` [s] of mission time), the
    world's loop (its ``main`` metrics) fell behind, or the hypervisor took at least
    ``STALL_STEAL_PCT`` [%]."""
    skipped, late = world.get("tick.skipped_steps", 0), world.get("tick.late_mean_ms", 0.0)
    overruns, ticks = world.get("tick.overruns", 0), world.get("tick.ticks", 0)
    why = []
    if ready_at_s > 0:
        why.append(f"the fleet was ready {ready_at_s:.1f} s after t = 0 (its start-up starved)")
    if skipped > 0 or late > settings.STALL_LATE_MEAN_MS:
        why.append(
            f"world loop stalled ({skipped} steps skipped, ticks {late:.1f} ms late on average)"
        )
    elif ticks and overruns > settings.STALL_OVERRUN_FRACTION * ticks:
        why.append(
            f"machine starved ({overruns} of the world's {ticks} ticks, "
            f"{100 * overruns / ticks:.1f} %, started a whole tick late)"
        )
    if steal_pct is not None and (why or steal_pct >= settings.STALL_STEAL_PCT):
        meanwhile = " meanwhile" if why else ""
        why.append(f"the hypervisor took {steal_pct:.1f} % of the CPUs{meanwhile}")
    return "; ".join(why) or None


def write_csv(rec: RunRecord) -> None:
    """poses.csv, events.csv, telemetry.csv and marks.json into the run folder (post-mortem)."""
    with (rec.run_dir / "poses.csv").open("w") as fh:
        fh.write("t,agent,x,y\n")
        for i, ps in sorted(rec.observer.poses.items()):
            fh.writelines(f"{t:.4f},{i},{x:.5f},{y:.5f}\n" for t, x, y in ps)
    with (rec.run_dir / "events.csv").open("w") as fh:
        fh.write("t,agent,kind,detail\n")
        rows = [(t, a, k, d) for t, a, k, d in rec.observer.events]
        rows += [
            (x.t, i, "access", f"beta_hat={x.beta_hat} omega={x.omega} tau_next={x.tau_next}")
            for i, xs in rec.probe.accesses.items()
            for x in xs
        ]
        rows += [(t, a, "measurement", d) for t, a, d in rec.probe.measurements]
        fh.writelines(f'{t:.4f},{a},{k},"{d}"\n' for t, a, k, d in sorted(rows))
    with (rec.run_dir / "telemetry.csv").open("w") as fh:
        fh.write("t,agent,x_hat,y_hat,beta_hat,omega\n")
        fh.writelines(
            f"{m.t:.4f},{m.agent},{m.x_hat:.5f},{m.y_hat:.5f},{m.beta_hat:.5f},{m.omega:.5f}\n"
            for m, _ in sorted(rec.probe.telemetry, key=lambda r: (r[0].t, r[0].agent))
        )
    (rec.run_dir / "marks.json").write_text(json.dumps(rec.marks, indent=1))


def kill(name: str, supervised: bool = False) -> Callable[..., None]:
    """An action: SIGKILL child ``name`` and wait (bounded) until it is gone.  The launcher's
    supervision takes it as stopped on purpose (with ``supervision.restart = false``, a role
    left out); ``supervised``: the kill comes from outside, a crash to the supervisor, which
    restarts it (:func:`when_restarted`)."""

    def do(fleet: Fleet, rec: RunRecord) -> None:
        child = fleet.sup.children[name]
        before = fleet.mission_time()
        if supervised:
            os.kill(child.pid, signal.SIGKILL)
        else:
            child.kill()
        if child.wait(5.0) is None:
            raise RuntimeError(f"{name} did not die within 5 s of SIGKILL")
        if name.startswith("agent-"):
            ends = rec.ends.setdefault(int(name.removeprefix("agent-")), [])
            ends.append((before, fleet.mission_time()))

    return do


def when_restarted(role: str, then: Callable[[Fleet, RunRecord], None]) -> Callable[..., None]:
    """An action: pump the fleet until the supervisor has recorded ``role`` restarted and ready
    (``fleet.watch.restarts``), at most its back-off plus its readiness timeout, then ``then``
    (not if it was not restarted: the scenario's checks say so)."""

    def do(fleet: Fleet, rec: RunRecord) -> None:
        watch = fleet.watch
        deadline = time.monotonic() + fleet.cfg.supervision.backoff_s + watch.ready_timeout_s
        while not any(r["role"] == role for r in watch.restarts):
            if watch.failed is not None or time.monotonic() > deadline:
                return
            fleet.pump(0.05)
            rec.probe.drain()
        then(fleet, rec)

    return do

"""The network-fault suite: scenarios, their runner and the results table (``circumnav faults``).

Each scenario runs the whole fleet as real OS processes on loopback (:class:`deploy.up.Fleet`)
with one fault injected, and returns one :class:`FaultResult` row: the fault, its parameters,
pass/fail, the recovery time, the extra cloud accesses against a baseline run without the fault
(same seed, same initial positions), the acknowledged rows lost (must be 0) and notes.  A
scenario is a function ``f(seed, out, base) -> FaultResult``; ``base`` is the baseline
:class:`RunRecord` (run once, shared), ``out`` the folder that receives the run folders.

Definitions (N = 5, κ = 1, α = 0.5, single-integrator vehicles, start radius 1.2-2.0 m):

* *formation*: over the last ``TAIL_S`` seconds of the mission, the distance errors
  ``|‖y_i − x‖ − D*|`` are below ``tol·D*`` and the angle errors ``|β_i − 2π/N|`` below
  ``tol·2π/N`` (``tol`` = ``TOL`` = 10 % as in ``tests/integration/test_fleet_mission.py``;
  looser where a scenario says so), from the motion-capture poses the observer saw, applied
  to the 90th percentile over the window of each sample's worst error: a scheduling stall of
  a loaded machine moves every vehicle off the circle together for 0.1-0.5 s;
* *recovery time*: from the end of the fault to the first in-tolerance sample from which
  every 1 s window to the end has >= 80 % of its samples within tolerance (0 if it never
  left);
* *acknowledged upload*: an upload the agent itself saw acknowledged.  The agent publishes an
  ``access`` event for each new row (its ``t`` is the row's τ) and a ``timeout`` event
  "cloud upload; re-sending" for each unacknowledged attempt; an attempt that was neither
  timed out nor cut short (by the next access, a kill or the stop) before its deadline
  ``request_timeout_s`` (+ ``ACK_MARGIN_S`` of scheduling slack) was acknowledged
  (:func:`acked_uploads`).  *Data lost* counts agents whose final row in the cloud's SQLite
  file is older than their last acknowledged upload, or differs from what the agent
  announced for that τ (:func:`row_problems`).

Pure helpers (no clock, socket or process) come first and are unit-tested; then the run
machinery (a side Zenoh session, the fleet runner, network namespaces), the scenarios, and the
suite with its command line.  ``python -m deploy.faults netns-exec NS MODULE ARGS...`` is the
small exec wrapper that starts a process inside network namespace ``NS``.
"""

from __future__ import annotations

import contextlib
import itertools
import json
import math
import os
import queue
import re
import shutil
import socket
import sqlite3
import subprocess
import sys
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from agent.core.geometry import TWO_PI
from agent.core.row import CloudRow
from deploy import wire
from deploy.config import DeployConfig, load_config
from deploy.observer import Observer
from deploy.ports import free_port, free_udp_block
from deploy.up import Fleet

N = 5
MISSION_S = 25.0  # mission time of every run [s]
FAULT_T = 8.0  # when a timed fault starts [s]; the baseline is formed within 10 % by ~6 s
TAIL_S = 5.0  # the formation is judged over the last TAIL_S of the mission [s]
TOL = 0.10  # formation tolerance, fraction of D* and of 2π/N
LOOSE = 0.30  # the looser tolerance of a fleet flying through a lossy, late radio link
ACK_MARGIN_S = 0.1  # scheduling slack added to the request timeout when reading acks [s]
STALL_LATE_MEAN_MS = 3.0  # a run whose world ticks are later than this on average is re-made
BASE_OVERRIDES: dict[str, str] = {
    "fleet.kappa": "1.0",
    "fleet.alpha": "0.5",
    "vehicles.model": '"single_integrator"',
    "initial.radius_min": "1.2",
    "initial.radius_max": "2.0",
}
LINKS = ("cloud", "mocap", "bearing", "command", "mavlink")
SEED = 18
"""Default seed: its start has no two agents within 0.55 rad of bearing of each other.  (With
seed 1 agents 4 and 5 start 0.01 rad apart and, under timing noise, sometimes swap order and
settle in the m = 2 formation, a run-to-run difference that would mask the faults.)"""


# =========================================================================== results


@dataclass(frozen=True, slots=True)
class Check:
    """One assertion of a scenario: its name, whether it held, and the numbers behind it."""

    name: str
    ok: bool
    detail: str


@dataclass(frozen=True, slots=True)
class FaultResult:
    """One row of the fault table.

    Attributes:
        fault: scenario name.
        parameters: the injected fault, in config terms.
        outcome: ``"pass"`` (every check held), ``"fail"`` or ``"skip"`` (not possible here).
        recovery_s: recovery time [s] (see the module docstring); NaN if not applicable.
        extra_accesses: cloud accesses of the fleet minus the baseline's (None: no fleet run).
        data_lost: acknowledged rows lost or corrupted (must be 0).
        notes: the key numbers, short.
        checks: every assertion made.
        wall_s: wall-clock duration of the scenario [s].
        run_dir: where its run folders are.
    """

    fault: str
    parameters: str
    outcome: str
    recovery_s: float
    extra_accesses: int | None
    data_lost: int
    notes: str
    checks: tuple[Check, ...] = ()
    wall_s: float = 0.0
    run_dir: str = ""

    def check(self, name: str) -> Check:
        for c in self.checks:
            if c.name == name:
                return c
        raise KeyError(f"{self.fault}: no check named {name!r} ({[c.name for c in self.checks]})")

    def failed(self) -> list[Check]:
        return [c for c in self.checks if not c.ok]


def outcome_of(checks: Sequence[Check]) -> str:
    return "pass" if checks and all(c.ok for c in checks) else "fail"


# =========================================================================== pure analysis


@dataclass(frozen=True, slots=True)
class AccessInfo:
    """What an ``access`` event announced: the new row's τ [s] and content."""

    t: float
    beta_hat: float | None
    omega: float
    tau_next: float


_ACCESS = re.compile(r"beta_hat=(\S+) omega=(\S+) tau_next=(\S+)")


def parse_access(t: float, detail: str) -> AccessInfo | None:
    """The access event detail ``beta_hat=B omega=W tau_next=T`` (B may be ``none``)."""
    m = _ACCESS.fullmatch(detail)
    if m is None:
        return None
    try:
        bh = None if m.group(1) == "none" else float(m.group(1))
        return AccessInfo(t, bh, float(m.group(2)), float(m.group(3)))
    except ValueError:
        return None


def acked_uploads(
    accesses: Sequence[float],
    retries: Sequence[float],
    ends: Sequence[tuple[float, float]],
    timeout: float,
    rejects: Sequence[float] = (),
    margin: float = ACK_MARGIN_S,
) -> list[tuple[float, float]]:
    """``(tau, acked_by)`` of every upload the agent provably saw acknowledged.

    ``accesses``: τ of each row the agent produced; ``retries``: times of its "cloud upload;
    re-sending" timeouts (each starts a new attempt); ``ends``: intervals ``(lo, hi)`` within
    which its process ended (a kill, the final stop: ``(t, inf)``); ``rejects``: times of
    ``write_rejected`` events; all on the agent's clock [s].  The upload of row k is retried
    until acknowledged or superseded by the next access; its last attempt started at ``s``
    (the access, or the last retry before the window closes), so if the window stayed open for
    ``timeout + margin`` after ``s`` without a retry, that attempt was acknowledged, by
    ``s + timeout`` at the latest.  Rows made while the process may already have been ending
    (``lo < tau <= hi``, or after every known end) are never counted.
    """
    acc, ret = sorted(accesses), sorted(retries)
    out = []
    for k, a in enumerate(acc):
        if any(lo < a <= hi for lo, hi in ends):
            continue
        later = [lo for lo, _ in ends if lo >= a]
        if not later:
            continue
        close = min(acc[k + 1] if k + 1 < len(acc) else math.inf, *later)
        if any(a <= r < close for r in rejects):
            continue
        s = max([a, *(r for r in ret if a < r < close)])
        if close - s >= timeout + margin:
            out.append((a, s + timeout))
    return out


def row_problems(
    rows: Mapping[int, CloudRow],
    acked: Mapping[int, Sequence[float]],
    announced: Mapping[int, Sequence[AccessInfo]],
) -> list[tuple[int, str]]:
    """``(agent, why)`` for every agent whose row in the cloud does not hold what it saw
    acknowledged (empty: all good).

    Agent i's row must be at least as new as its last acknowledged τ, and a row whose τ the
    agent announced must carry the announced ω and τ_next (to the event's printed precision:
    4 and 3 decimals)."""
    problems = []
    for i, taus in sorted(acked.items()):
        if not taus:
            continue
        want = max(taus)
        row = rows.get(i)
        if row is None:
            problems.append((i, f"agent {i}: no row, last acknowledged tau {want:.3f}"))
        elif row.tau < want:
            problems.append((i, f"agent {i}: row tau {row.tau:.3f} < acknowledged {want:.3f}"))
    for i, row in sorted(rows.items()):
        info = {a.t: a for a in announced.get(i, ())}.get(row.tau)
        if info is None:
            continue
        if abs(row.omega - info.omega) > 6e-5 or abs(row.tau_next - info.tau_next) > 6e-4:
            problems.append((i, f"agent {i}: row (omega {row.omega:.4f}, tau_next "
                             f"{row.tau_next:.3f}) differs from the announced "
                             f"({info.omega:.4f}, {info.tau_next:.3f})"))
    return problems


Series = Sequence[tuple[float, Sequence[float], Sequence[float]]]


def window_errors(
    series: Series, t0: float, t1: float, n: int, q: float = 1.0
) -> tuple[float, float] | None:
    """The ``q``-quantile over samples with t0 <= t <= t1 of each sample's max |dist − D*|
    [m] and max |β − 2π/N| [rad] (``q = 1``: the worst sample)."""
    rows = [(max(abs(x) for x in d), max(abs(x - TWO_PI / n) for x in b))
            for t, d, b in series if t0 <= t <= t1]
    if not rows:
        return None
    return (float(np.quantile([r[0] for r in rows], q)),
            float(np.quantile([r[1] for r in rows], q)))


def in_tolerance(series: Series, n: int, d_star: float, tol: float) -> list[tuple[float, bool]]:
    """(t, formation within ``tol``) per sample."""
    return [(t, max(abs(x) for x in d) <= tol * d_star
             and max(abs(x - TWO_PI / n) for x in b) <= tol * TWO_PI / n) for t, d, b in series]


def recovery_time(
    series: Series, t_start: float, t_end: float, n: int, d_star: float, tol: float,
    window_s: float = 1.0,
) -> float:
    """Seconds from ``t_end`` (the fault's end) to the first in-tolerance sample at or after
    ``t_start`` from which every ``window_s`` window to the end has at least 80 % of its
    samples within ``tol`` (0 if it never left; NaN if it is not back by the end).  The 80 %
    lets a stall of the shared machine, which moves every vehicle off the circle together for
    0.1-0.2 s, pass."""
    flags = [(t, ok) for t, ok in in_tolerance(series, n, d_star, tol) if t >= t_start]
    if not flags:
        return math.nan
    ts = np.array([t for t, _ in flags])
    csum = np.concatenate([[0.0], np.cumsum([float(ok) for _, ok in flags])])
    hi = np.searchsorted(ts, ts + window_s, "right")
    frac = (csum[hi] - csum[np.arange(len(ts))]) / (hi - np.arange(len(ts)))
    good = frac >= 0.8
    k = len(flags)
    while k > 0 and good[k - 1]:
        k -= 1
    while k < len(flags) and not flags[k][1]:
        k += 1
    if k == len(flags) or not good[-1]:
        return math.nan
    return max(0.0, flags[k][0] - t_end)


def angular_rate(
    poses: Sequence[tuple[float, float, float]], target: tuple[float, float], t0: float, t1: float
) -> float:
    """Mean counterclockwise angular speed [rad/s] about ``target`` over [t0, t1] (least
    squares on the unwrapped angle); NaN with fewer than 3 samples."""
    pts = [(t, x, y) for t, x, y in poses if t0 <= t <= t1]
    if len(pts) < 3:
        return math.nan
    ts = np.array([p[0] for p in pts])
    th = np.unwrap(np.arctan2([p[2] - target[1] for p in pts], [p[1] - target[0] for p in pts]))
    return float(np.polyfit(ts, th, 1)[0])


def speeds(track: Sequence[tuple[float, float, float, float]]) -> list[tuple[float, float]]:
    """(t, horizontal speed [m/s]) between consecutive samples (t, x, y, z)."""
    out = []
    for (t0, x0, y0, _), (t1, x1, y1, _) in itertools.pairwise(track):
        if t1 > t0:
            out.append((t1, math.hypot(x1 - x0, y1 - y0) / (t1 - t0)))
    return out


def first_still(
    track: Sequence[tuple[float, float, float, float]], t_from: float, v_tol: float = 0.1
) -> float:
    """First time >= t_from at which the horizontal speed is below ``v_tol`` (NaN: never)."""
    return next((t for t, v in speeds(track) if t >= t_from and v < v_tol), math.nan)


def first_below(
    track: Sequence[tuple[float, float, float, float]], t_from: float, z: float
) -> float:
    """First time >= t_from at which the altitude is below ``z`` [m] (NaN: never)."""
    return next((t for t, _, _, zz in track if t >= t_from and zz < z), math.nan)


def estimate_offset(samples: Sequence[tuple[float, float]]) -> float:
    """Clock offset [s] of a sender from ``(stamp, arrival)`` pairs, the stamp on the sender's
    clock and the arrival on ours: ``stamp − arrival = offset − latency``, so the largest
    difference (the least-delayed message) estimates the offset, biased low by the minimum
    one-way latency (~0.1-0.5 ms on loopback)."""
    if not samples:
        return math.nan
    return max(s - a for s, a in samples)


def fmt(x: float | None, spec: str = ".2f") -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "-"
    return format(x, spec)


def format_table(rows: Sequence[FaultResult]) -> str:
    """The results as a Markdown table."""
    head = (
        "| fault | parameters | outcome | recovery [s] | extra accesses | data lost | notes |\n"
        "|---|---|---|---|---|---|---|"
    )
    lines = [head]
    for r in rows:
        extra = "-" if r.extra_accesses is None else f"{r.extra_accesses:+d}"
        cells = [r.fault, r.parameters, r.outcome, fmt(r.recovery_s), extra, str(r.data_lost),
                 r.notes]
        lines.append("| " + " | ".join(c.replace("|", "/") for c in cells) + " |")
    return "\n".join(lines)


# =========================================================================== configuration


# free_port and free_udp_block: deploy.ports (shared with the tests and benchmarks)


def fault_config(seed: int, overrides: Mapping[str, str] | None = None, n: int = N) -> DeployConfig:
    """The suite's fleet on fresh loopback ports; ``seed`` seeds the start and every link."""
    values = {
        "fleet.n": str(n),
        "fleet.name": f"faults{free_port()}",
        "zenoh.router": f'"tcp/127.0.0.1:{free_port()}"',
        "vehicles.base_port": str(free_udp_block(n)),
        "initial.seed": str(seed),
        **{f"links.{name}.seed": str(seed) for name in LINKS},
        **BASE_OVERRIDES,
    }
    values.update(overrides or {})
    return load_config(None, values)


# =========================================================================== the side session


class Probe:
    """A second Zenoh session recording what the observer does not keep: access details,
    vehicle status, agent telemetry (with arrival times), and optionally full poses with z.
    Callbacks only enqueue the raw sample and its arrival time; :meth:`drain` decodes."""

    def __init__(self, cfg: DeployConfig, epoch: float, poses: bool = False) -> None:
        self.cfg, self.epoch, self.want_poses = cfg, epoch, poses
        self.accesses: dict[int, list[AccessInfo]] = {}
        self.status: list[wire.VehicleStatus] = []
        self.telemetry: list[tuple[wire.AgentTelemetry, float]] = []
        self.poses: dict[int, list[tuple[float, float, float, float]]] = {}
        self._inbox: queue.SimpleQueue[tuple[str, bytes, float]] = queue.SimpleQueue()
        self._session: Any = None
        self._subs: list[Any] = []

    def __enter__(self) -> Probe:
        from deploy.session import client_config, direct, open_session

        p = self.cfg.key_prefix
        self._session = open_session(client_config([self.cfg.zenoh.router]), 10.0)
        box = self._inbox

        def sink(kind: str) -> Any:
            def cb(sample: Any) -> None:
                box.put((kind, sample.payload.to_bytes(), time.time()))

            return direct(cb)

        keys = [("event", wire.event_key(p, "*")), ("status", wire.status_key(p, "*")),
                ("telemetry", wire.telemetry_key(p, "*"))]
        if self.want_poses:
            keys.append(("pose", wire.pose_key(p, "*")))
        self._subs = [self._session.declare_subscriber(k, sink(kind)) for kind, k in keys]
        return self

    def __exit__(self, *exc: object) -> None:
        try:
            for s in self._subs:
                with contextlib.suppress(Exception):
                    s.undeclare()
        finally:
            if self._session is not None:
                self._session.close()
                self._session = None

    def drain(self) -> None:
        while True:
            try:
                kind, data, arrival = self._inbox.get_nowait()
            except queue.Empty:
                return
            try:
                self._on(kind, data, arrival - self.epoch)
            except wire.WireError:
                continue

    def _on(self, kind: str, data: bytes, arrival: float) -> None:
        if kind == "event":
            e = wire.decode(data, wire.AgentEvent)
            if e.kind == "access" and (info := parse_access(e.t, e.detail)) is not None:
                self.accesses.setdefault(e.agent, []).append(info)
        elif kind == "status":
            self.status.append(wire.decode(data, wire.VehicleStatus))
        elif kind == "telemetry":
            self.telemetry.append((wire.decode(data, wire.AgentTelemetry), arrival))
        else:
            pose = wire.decode(data, wire.Pose)
            track = self.poses.setdefault(pose.agent, [])
            if not track or pose.t - track[-1][0] >= 0.02:
                track.append((pose.t, pose.x, pose.y, pose.z))


# =========================================================================== the runner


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
    probe: Probe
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

    def accesses(self) -> int:
        return sum(len(v) for v in self.observer.accesses.values())

    def agent_metrics(self, i: int) -> dict[str, Any]:
        return self.processes.get(f"agent-{i}", {})  # type: ignore[no-any-return]

    def events(self, agent: int, kind: str, prefix: str = "") -> list[float]:
        return [t for t, a, k, d in self.observer.events
                if a == agent and k == kind and d.startswith(prefix)]


def read_rows(db: Path) -> dict[int, CloudRow]:
    """The rows of the cloud's SQLite file (read-only)."""
    if not db.exists():
        return {}
    conn = sqlite3.connect(f"file:{db}?mode=ro", uri=True)
    try:
        cur = conn.execute("SELECT agent, tau, phi_x, phi_y, omega, tau_next FROM rows")
        return {a: CloudRow(a, tau, (px, py), om, tn) for a, tau, px, py, om, tn in cur}
    finally:
        conn.close()


def cloud_db(rec_or_fleet: RunRecord | Fleet) -> Path:
    db = Path(rec_or_fleet.cfg.cloud.db)
    return db if db.is_absolute() else rec_or_fleet.run_dir / db


def run_fleet(
    name: str,
    cfg: DeployConfig,
    out: Path,
    *,
    mission_s: float = MISSION_S,
    actions: Sequence[Action] = (),
    agent_args: Mapping[int, list[str]] | None = None,
    offsets: Mapping[int, float] | None = None,
    poses: bool = False,
    make_fleet: Callable[..., Fleet] = Fleet,
    reruns: int = 1,
) -> RunRecord:
    """Run the fleet ``cfg`` for ``mission_s`` seconds of mission time with ``actions``.

    ``offsets``: agents' clock offsets [s] (only to read their stamps; pass the matching
    ``--clock-offset`` in ``agent_args``).  Every wait is bounded: start-up by the fleet's
    readiness deadlines, the mission by ``mission_s``, actions by their own deadlines, the stop
    by the supervisor's timeouts.  A run during which the machine did not keep up
    (:func:`machine_stall`) is made again, at most ``reruns`` times; the record says why.
    """
    why: list[str] = []
    wall = 0.0
    for attempt in range(reruns + 1):
        rec = _run_once(name if attempt == 0 else f"{name}-rerun{attempt}", cfg, out,
                        mission_s, actions, agent_args, offsets, poses, make_fleet)
        wall += rec.wall_s
        stall = machine_stall(rec)
        if stall is None:
            break
        why.append(stall)
    rec.extras["stalls"] = why
    rec.wall_s = wall
    return rec


def machine_stall(rec: RunRecord) -> str | None:
    """Why the run does not count (the world's 200 Hz loop fell behind: every process was
    starved), or None."""
    main = rec.processes.get("world", {}).get("main", {})
    skipped, late = main.get("tick.skipped_steps", 0), main.get("tick.late_mean_ms", 0.0)
    if skipped > 0 or late > STALL_LATE_MEAN_MS:
        return f"world loop stalled ({skipped} steps skipped, ticks {late:.1f} ms late on average)"
    return None


def _run_once(
    name: str,
    cfg: DeployConfig,
    out: Path,
    mission_s: float,
    actions: Sequence[Action],
    agent_args: Mapping[int, list[str]] | None,
    offsets: Mapping[int, float] | None,
    poses: bool,
    make_fleet: Callable[..., Fleet],
) -> RunRecord:
    run_dir = out / name
    shutil.rmtree(run_dir, ignore_errors=True)
    start = time.monotonic()
    args = {i: list(v) for i, v in (agent_args or {}).items()}
    with make_fleet(cfg, run_dir, recording=False, agent_args=args) as fleet:
        probe = Probe(cfg, fleet.epoch, poses=poses)
        rec = RunRecord(name, cfg, run_dir, fleet.observer, probe, dict(offsets or {}))
        with probe:
            todo = sorted(actions, key=lambda a: a.t)
            while (now := fleet.mission_time()) < mission_s:
                if todo and now >= todo[0].t:
                    act = todo.pop(0)
                    rec.marks[act.label] = fleet.mission_time()
                    act.do(fleet, rec)
                    rec.marks[act.label + ".done"] = fleet.mission_time()
                    continue
                until = todo[0].t if todo else mission_s
                fleet.pump(max(0.0, min(0.1, until - now)))
                probe.drain()
            rec.marks["stop"] = fleet.mission_time()
            rec.pids = {k: c.pid for k, c in fleet.sup.children.items()}
            rec.codes = fleet.stop()
            probe.drain()
        rec.processes = fleet.metrics(rec.codes)["processes"]
    rec.rows = read_rows(cloud_db(rec))
    for i in range(1, cfg.fleet.n + 1):
        rec.ends.setdefault(i, []).append((rec.marks["stop"] + rec.offsets.get(i, 0.0), math.inf))
    write_csv(rec)
    rec.wall_s = time.monotonic() - start
    return rec


def write_csv(rec: RunRecord) -> None:
    """poses.csv, events.csv (accesses with their details included) and marks.json into the
    run folder, for a post-mortem."""
    with (rec.run_dir / "poses.csv").open("w") as fh:
        fh.write("t,agent,x,y\n")
        for i, ps in sorted(rec.observer.poses.items()):
            fh.writelines(f"{t:.4f},{i},{x:.5f},{y:.5f}\n" for t, x, y in ps)
    with (rec.run_dir / "events.csv").open("w") as fh:
        fh.write("t,agent,kind,detail\n")
        rows = [(t, a, k, d) for t, a, k, d in rec.observer.events]
        rows += [(x.t, i, "access", f"beta_hat={x.beta_hat} omega={x.omega} "
                  f"tau_next={x.tau_next}") for i, xs in rec.probe.accesses.items() for x in xs]
        fh.writelines(f"{t:.4f},{a},{k},\"{d}\"\n" for t, a, k, d in sorted(rows))
    (rec.run_dir / "marks.json").write_text(json.dumps(rec.marks, indent=1))


def kill(name: str, then: Callable[[Fleet, RunRecord], None] | None = None) -> Callable[..., None]:
    """An action: SIGKILL child ``name`` and wait (bounded) until it is gone."""

    def do(fleet: Fleet, rec: RunRecord) -> None:
        child = fleet.sup.children[name]
        before = fleet.mission_time()
        child.kill()
        if child.wait(5.0) is None:
            raise RuntimeError(f"{name} did not die within 5 s of SIGKILL")
        if name.startswith("agent-"):
            i = int(name.removeprefix("agent-"))
            d = rec.offsets.get(i, 0.0)
            rec.ends.setdefault(i, []).append((before + d, fleet.mission_time() + d))
        if then is not None:
            then(fleet, rec)

    return do


def restart(name: str) -> Callable[..., None]:
    def do(fleet: Fleet, rec: RunRecord) -> None:
        fleet.restart(name)

    return do


# =========================================================================== common checks


def acked_by_agent(rec: RunRecord) -> dict[int, list[tuple[float, float]]]:
    """Each agent's acknowledged uploads ``(tau, acked_by)`` from its events (agent clock)."""
    out = {}
    for i in range(1, rec.n + 1):
        out[i] = acked_uploads(
            rec.observer.accesses.get(i, []),
            rec.events(i, "timeout", "cloud upload"),
            rec.ends.get(i, []),
            rec.cfg.cloud.request_timeout_s,
            rejects=rec.events(i, "write_rejected"),
        )
    return out


def data_check(rec: RunRecord) -> tuple[Check, int]:
    """No acknowledged row lost: the final SQLite rows against each agent's acknowledged
    uploads (:func:`acked_uploads`, :func:`row_problems`).  Returns the check and the number
    of agents whose acknowledged data is not in the cloud."""
    acked = acked_by_agent(rec)
    problems = row_problems(rec.rows, {i: [a for a, _ in v] for i, v in acked.items()},
                            rec.probe.accesses)
    n_acked = sum(len(v) for v in acked.values())
    lost = len({i for i, _ in problems})
    detail = (f"{n_acked} of {rec.accesses()} uploads provably acknowledged; final SQLite "
              f"rows {len(rec.rows)}/{rec.n}")
    if problems:
        detail += "; " + "; ".join(why for _, why in problems)
    return Check("data", lost == 0 and n_acked > 0 and len(rec.rows) == rec.n, detail), lost


def process_check(rec: RunRecord) -> Check:
    import psutil

    def running(pid: int) -> bool:
        try:
            return psutil.Process(pid).status() != psutil.STATUS_ZOMBIE
        except psutil.Error:
            return False

    bad = {k: c for k, c in rec.codes.items() if c != 0}
    alive = [k for k, pid in rec.pids.items() if running(pid)]
    return Check("processes", not bad and not alive,
                 f"exit codes not 0: {bad or 'none'}; left running: {alive or 'none'}")


def formation_check(rec: RunRecord, tol: float = TOL, name: str = "formation") -> Check:
    """Formation over the last TAIL_S: the 90th percentile of the per-sample worst errors
    within ``tol`` (the worst sample is reported too)."""
    t1 = rec.marks["stop"]
    q90 = window_errors(rec.series(), t1 - TAIL_S, t1, rec.n, 0.9)
    worst = window_errors(rec.series(), t1 - TAIL_S, t1, rec.n)
    if q90 is None or worst is None:
        return Check(name, False, "no poses in the tail window")
    d_star = rec.cfg.fleet.d_star
    ok = q90[0] < tol * d_star and q90[1] < tol * TWO_PI / rec.n
    return Check(name, ok, f"last {TAIL_S:.0f} s, p90 (max): |dist-D*| {q90[0]:.3f} "
                 f"({worst[0]:.3f}) m, |beta-2pi/N| {q90[1]:.3f} ({worst[1]:.3f}) rad; "
                 f"tolerance {tol:.0%} = {tol * d_star:.3f} m, {tol * TWO_PI / rec.n:.3f} rad")


def finish(
    fault: str,
    parameters: str,
    rec: RunRecord,
    base: RunRecord | None,
    checks: list[Check],
    notes: list[str],
    recovery_s: float = math.nan,
    tol: float = TOL,
    wall_s: float | None = None,
    mission: Check | None = None,
) -> FaultResult:
    """The row of a fleet scenario: the mission check (default: the formation at ``tol``),
    its own checks, then data and processes."""
    data, lost = data_check(rec)
    first = mission if mission is not None else formation_check(rec, tol)
    all_checks = [first, *checks, data, process_check(rec)]
    extra = rec.accesses() - base.accesses() if base is not None else None
    stalls = rec.extras.get("stalls", [])
    if stalls:
        notes = [*notes, f"re-run {len(stalls)}x: {stalls[0]}"]
    return FaultResult(fault, parameters, outcome_of(all_checks), recovery_s, extra, lost,
                       "; ".join(notes), tuple(all_checks),
                       rec.wall_s if wall_s is None else wall_s, str(rec.run_dir))


def link_totals(rec: RunRecord, link: str) -> dict[str, float]:
    """Sum of every agent's counters of its own ``link`` model (both legs)."""
    tot: dict[str, float] = {}
    for i in range(1, rec.n + 1):
        for leg in rec.agent_metrics(i).get(f"link_{link}", {}).values():
            for k, v in leg.items():
                tot[k] = tot.get(k, 0) + v
    return tot


def timeouts(rec: RunRecord) -> int:
    return sum(rec.observer.timeouts.values())


def converge_time(rec: RunRecord, tol: float = TOL) -> float:
    """First time from which the formation stays within ``tol`` (NaN: never)."""
    t = recovery_time(rec.series(), 0.0, 0.0, rec.n, rec.cfg.fleet.d_star, tol)
    return t


# =========================================================================== scenarios


def run_baseline(seed: int, out: Path) -> RunRecord:
    """The fleet without a fault: the reference every scenario compares with."""
    return run_fleet("baseline", fault_config(seed), out)


def baseline_row(base: RunRecord) -> FaultResult:
    notes = [f"formed (10 %) from t = {fmt(converge_time(base), '.1f')} s",
             f"{base.accesses()} accesses", f"{timeouts(base)} timeouts"]
    return finish("baseline", "no fault", base, None, [], notes)


def _cloud_loss(
    name: str, seed: int, out: Path, base: RunRecord, link: Mapping[str, str], text: str
) -> FaultResult:
    cfg = fault_config(seed, {f"links.cloud.{k}": v for k, v in link.items()})
    rec = run_fleet(name, cfg, out)
    tot = link_totals(rec, "cloud")
    dropped = tot.get("dropped_loss", 0) + tot.get("dropped_burst", 0)
    sent = tot.get("sent", 0)
    checks = [
        Check("drops_counted", dropped > 0 and timeouts(rec) > 0,
              f"link model dropped {dropped:.0f} of {sent:.0f} messages "
              f"({dropped / max(sent, 1):.1%}); {timeouts(rec)} timeouts"),
    ]
    notes = [f"dropped {dropped / max(sent, 1):.0%} of {sent:.0f} msgs",
             f"{timeouts(rec)} timeouts",
             f"formed (10 %) from t = {fmt(converge_time(rec), '.1f')} s "
             f"(baseline {fmt(converge_time(base), '.1f')})"]
    return finish(name, text, rec, base, checks, notes)


def cloud_loss(seed: int, out: Path, base: RunRecord) -> FaultResult:
    """Agent<->cloud: 20 % independent loss, 50 ± 20 ms delay (uniform), both legs."""
    link = {"loss_p": "0.2", "delay_s": "0.05", "jitter": '"uniform"', "jitter_scale_s": "0.02"}
    return _cloud_loss("cloud_loss", seed, out, base, link,
                       "links.cloud loss_p=0.2, delay 50±20 ms (uniform)")


def cloud_burst(seed: int, out: Path, base: RunRecord) -> FaultResult:
    """Agent<->cloud: Gilbert–Elliott bursts (good->bad 0.05, bad->good 0.25: mean burst of 4
    messages, 17 % loss on average), 50 ± 20 ms delay."""
    link = {"p_good_to_bad": "0.05", "p_bad_to_good": "0.25", "loss_in_good": "0.0",
            "loss_in_bad": "1.0", "delay_s": "0.05", "jitter": '"uniform"',
            "jitter_scale_s": "0.02"}
    return _cloud_loss("cloud_burst", seed, out, base, link,
                       "links.cloud Gilbert-Elliott g->b 0.05, b->g 0.25, loss 0/1, 50±20 ms")


def _collect_rows(key: str) -> Callable[[Fleet, RunRecord], None]:
    def do(fleet: Fleet, rec: RunRecord) -> None:
        from deploy.status import collect

        rows = collect(fleet.cfg, timeout=1.0)["rows"]
        rec.extras[key] = {i: r for i, r in rows.items() if isinstance(r, CloudRow)}

    return do


def _read_disk(fleet: Fleet, rec: RunRecord) -> None:
    rec.extras["disk"] = read_rows(cloud_db(fleet))


def _after_restart(fleet: Fleet, rec: RunRecord) -> None:
    fleet.restart("cloud")
    _collect_rows("post")(fleet, rec)


def ride_out(rec: RunRecord, agent: int, t0: float, t1: float) -> tuple[float, float]:
    """(measured angular speed over [t0, t1], the agent's last ω announced before t0)."""
    rate = angular_rate(rec.observer.poses.get(agent, []), rec.target, t0, t1)
    d = rec.offsets.get(agent, 0.0)
    last = [a.omega for a in rec.probe.accesses.get(agent, []) if a.t < t0 + d]
    return rate, (last[-1] if last else math.nan)


def ride_out_check(rec: RunRecord, agents: Sequence[int], t0: float, t1: float) -> Check:
    worst = 0.0
    parts = []
    for i in agents:
        rate, omega = ride_out(rec, i, t0, t1)
        err = abs(rate - omega) / omega if math.isfinite(rate) and omega > 0 else math.inf
        worst = max(worst, err)
        parts.append(f"{i}: {rate:.3f} vs {omega:.3f}")
    return Check("ride_out", worst <= 0.05,
                 f"angular speed over [{t0:.1f}, {t1:.1f}] s vs last omega (rad/s) "
                 + ", ".join(parts) + f"; worst {worst:.1%} (tolerance 5 %)")


def cloud_kill(seed: int, out: Path, base: RunRecord) -> FaultResult:
    """SIGKILL the cloud at FAULT_T, restart it 3 s later (same SQLite file)."""
    t_kill, t_back = FAULT_T, FAULT_T + 3.0
    cfg = fault_config(seed)
    rec = run_fleet("cloud_kill", cfg, out, actions=[
        Action(t_kill - 0.5, "pre", _collect_rows("pre")),
        Action(t_kill, "kill", kill("cloud", _read_disk)),
        Action(t_back, "restart", _after_restart),
    ])
    kill_t, ready_t = rec.marks["kill"], rec.marks["restart.done"]
    pre, disk, post = (rec.extras.get(k, {}) for k in ("pre", "disk", "post"))
    acked = acked_by_agent(rec)
    missing = []
    for i in range(1, rec.n + 1):
        before = [tau for tau, by in acked[i] if by <= kill_t]
        need = max([*before, pre[i].tau if i in pre else -math.inf])
        got = post[i].tau if i in post else -math.inf
        on_disk = disk[i].tau if i in disk else -math.inf
        if got < need or on_disk < need:
            missing.append(f"agent {i}: needed tau >= {need:.3f}, disk {on_disk:.3f}, "
                           f"served {got:.3f}")
    n_pre = sum(1 for i in range(1, rec.n + 1) if acked[i] and acked[i][0][1] <= kill_t)
    outage = [t for i in range(1, rec.n + 1) for t in rec.events(i, "timeout", "cloud download")
              if kill_t <= t <= ready_t + 0.5]
    series = rec.series()
    rec_s = recovery_time(series, kill_t, ready_t, rec.n, cfg.fleet.d_star, TOL)
    checks = [
        Check("acked_rows_survive", len(post) == rec.n and not missing and n_pre == rec.n,
              f"rows served before the kill {len(pre)}, on disk after it {len(disk)}, served "
              f"after the restart {len(post)}; " + ("; ".join(missing) or "none missing")),
        Check("timeouts_counted", len(outage) >= rec.n,
              f"{len(outage)} download timeouts during the outage "
              f"[{kill_t:.1f}, {ready_t:.1f}] s"),
        ride_out_check(rec, range(1, rec.n + 1), kill_t + 0.5, t_back),
        Check("recovered", math.isfinite(rec_s), f"recovery {fmt(rec_s)} s after the restart"),
    ]
    took = ready_t - rec.marks["restart"]
    notes = [f"outage {ready_t - kill_t:.1f} s (restart ready in {took:.1f} s)",
             f"{len(outage)} download timeouts", "every acked row served after restart"
             if not missing else "ROWS MISSING"]
    return finish("cloud_kill", f"SIGKILL cloud at t={t_kill:.0f} s, restart at "
                  f"t={t_back:.0f} s", rec, base, checks, notes, rec_s)


def agent_restart(seed: int, out: Path, base: RunRecord) -> FaultResult:
    """SIGKILL agent 3 at FAULT_T and start it again 1 s later."""
    victim, watcher = 3, 2  # agent 2's neighbour is agent 3 (j = i mod N + 1)
    t_kill, t_back = FAULT_T, FAULT_T + 1.0
    cfg = fault_config(seed)
    rec = run_fleet("agent_restart", cfg, out, actions=[
        Action(t_kill, "kill", kill(f"agent-{victim}")),
        Action(t_back, "restart", restart(f"agent-{victim}")),
    ])
    kill_t, back_t = rec.marks["kill"], rec.marks["restart.done"]
    left = [t for t in rec.events(watcher, "neighbour_left") if t >= kill_t]
    joined = [t for t in rec.events(watcher, "neighbour_joined") if t >= kill_t]
    again = [a for a in rec.probe.accesses.get(victim, []) if a.t > back_t - 1.0]
    first = again[0] if again else None
    rec_s = recovery_time(rec.series(), kill_t, back_t, rec.n, cfg.fleet.d_star, TOL)
    checks = [
        Check("neighbour_left_joined", bool(left) and bool(joined) and left[0] < joined[0],
              f"agent {watcher}: neighbour_left at {fmt(left[0] if left else None)} s, "
              f"neighbour_joined at {fmt(joined[0] if joined else None)} s "
              f"(kill {kill_t:.2f}, ready again {back_t:.2f})"),
        Check("rejoined_from_cloud", first is not None and first.beta_hat is not None,
              "first access after the restart: "
              + (f"t = {first.t:.2f} s, beta_hat = {first.beta_hat}" if first else "none")),
        Check("recovered", math.isfinite(rec_s), f"recovery {fmt(rec_s)} s after the restart"),
    ]
    notes = [f"left seen {fmt(left[0] - kill_t if left else None)} s after the kill",
             f"joined {fmt(joined[0] - back_t if joined else None)} s after ready",
             f"first access {fmt(first.t - back_t if first else None)} s after ready"]
    return finish("agent_restart", f"SIGKILL agent {victim} at t={t_kill:.0f} s, restart at "
                  f"t={t_back:.0f} s", rec, base, checks, notes, rec_s)


def access_window(rec: RunRecord, agents: Sequence[int], t0: float, t1: float) -> int:
    return sum(1 for i in agents for t in rec.observer.accesses.get(i, []) if t0 <= t < t1)


def agent_partition(seed: int, out: Path, base: RunRecord) -> FaultResult:
    """Agent 3 alone cut off from the cloud for 6 s: a per-agent ``--set`` of its
    ``links.cloud.partitions`` (the cloud link model lives in the agent process)."""
    victim, t0, t1 = 3, FAULT_T, FAULT_T + 6.0
    cfg = fault_config(seed)
    args = {victim: ["--set", f"links.cloud.partitions=[[{t0}, {t1}]]"]}
    rec = run_fleet("agent_partition", cfg, out, agent_args=args)
    tot = rec.agent_metrics(victim).get("link_cloud", {})
    cut = sum(leg.get("dropped_partition", 0) for leg in tot.values())
    others = [i for i in range(1, rec.n + 1) if i != victim]
    n_f, n_b = access_window(rec, others, t0, t1), access_window(base, others, t0, t1)
    # the angles that do not involve the victim: beta_i for i, i + 1 != victim
    pairs = [i for i in range(1, rec.n + 1) if victim not in (i, i % rec.n + 1)]
    sub = [(t, d, [b[i - 1] for i in pairs]) for t, d, b in rec.series()]
    err = window_errors(sub, t0, t1, rec.n, 0.9)
    d_star = cfg.fleet.d_star
    undisturbed = err is not None and err[0] < TOL * d_star and err[1] < TOL * TWO_PI / rec.n
    back = [t for t in rec.observer.accesses.get(victim, []) if t >= t1]
    rec_s = back[0] - t1 if back else math.nan
    recover_bound = max(cfg.cloud.retry_backoff_s) + cfg.cloud.request_timeout_s + 0.25
    checks = [
        Check("cut_counted", cut > 0 and len(rec.events(victim, "timeout")) > 0,
              f"agent {victim}: {cut} messages dropped by the partition, "
              f"{len(rec.events(victim, 'timeout'))} timeouts"),
        ride_out_check(rec, [victim], t0 + 0.5, t1),
        Check("others_undisturbed",
              undisturbed and abs(n_f - n_b) <= max(3, 0.15 * n_b),
              f"during the cut (p90): |dist-D*| {fmt(err[0] if err else None, '.3f')} m, "
              f"|beta_i-2pi/N| for i in {pairs} {fmt(err[1] if err else None, '.3f')} rad; "
              f"others' accesses {n_f} "
              f"(baseline {n_b})"),
        # after a long cut the agent is at its last back-off step: its first attempt after the
        # cut comes within that step plus one request timeout (plus scheduling slack)
        Check("recovered", bool(back) and rec_s < recover_bound,
              f"agent {victim}'s first access after the cut {fmt(rec_s)} s after its end "
              f"(bound {recover_bound:.2f} s)"),
    ]
    notes = [f"{cut} msgs cut", f"others' accesses {n_f} vs {n_b} in baseline",
             f"first access {fmt(rec_s)} s after the cut"]
    return finish("agent_partition", f"agent {victim}: links.cloud partitions "
                  f"[[{t0:.0f}, {t1:.0f}]] (per-agent --set)", rec, base, checks, notes, rec_s)


# --------------------------------------------------------------------------- a real partition


class NetnsError(RuntimeError):
    """A network-namespace step failed (the message names the command and its stderr)."""


@dataclass(frozen=True, slots=True)
class Netns:
    """A network namespace joined to the host by a veth pair: ``host_ip`` on ``host_dev`` in
    the host, ``ns_ip`` on ``ns_dev`` inside ``name`` (a /30)."""

    name: str
    host_dev: str
    ns_dev: str
    host_ip: str
    ns_ip: str


def _ip(*args: str) -> None:
    try:
        r = subprocess.run(["ip", *args], capture_output=True, text=True, timeout=10)
    except (OSError, subprocess.TimeoutExpired) as exc:
        raise NetnsError(f"ip {' '.join(args)}: {exc}") from None
    if r.returncode != 0:
        raise NetnsError(f"ip {' '.join(args)}: {r.stderr.strip() or r.returncode}")


def _free_subnet() -> int:
    """c of a 10.213.c.0/30 no interface of the host uses."""
    used = subprocess.run(["ip", "-o", "-4", "addr"], capture_output=True, text=True,
                          timeout=10).stdout
    for c in range(os.getpid() % 200, os.getpid() % 200 + 256):
        if f"10.213.{c % 256}." not in used:
            return c % 256
    raise NetnsError("no free 10.213.c.0/30 subnet")


@contextlib.contextmanager
def veth_namespace() -> Iterator[Netns]:
    """Create a namespace and a veth pair with addresses; always delete both on the way out."""
    c = _free_subnet()
    tag = f"{os.getpid() % 100000}{c % 10}"
    ns = Netns(f"cnv{tag}", f"cnvh{tag}", f"cnvn{tag}", f"10.213.{c}.1", f"10.213.{c}.2")
    with contextlib.ExitStack() as stack:
        _ip("netns", "add", ns.name)
        stack.callback(_ip, "netns", "del", ns.name)
        _ip("link", "add", ns.host_dev, "type", "veth", "peer", "name", ns.ns_dev,
            "netns", ns.name)
        stack.callback(_ip, "link", "del", ns.host_dev)
        _ip("addr", "add", f"{ns.host_ip}/30", "dev", ns.host_dev)
        _ip("link", "set", ns.host_dev, "up")
        _ip("-n", ns.name, "addr", "add", f"{ns.ns_ip}/30", "dev", ns.ns_dev)
        _ip("-n", ns.name, "link", "set", ns.ns_dev, "up")
        _ip("-n", ns.name, "link", "set", "lo", "up")
        yield ns


def set_link(ns: Netns, up: bool) -> None:
    """Take the namespace's end of the veth down (a cable pulled) or up again."""
    _ip("-n", ns.name, "link", "set", ns.ns_dev, "up" if up else "down")


def netns_capability() -> str | None:
    """None if this machine can run a process in its own namespace and reach a TCP server of
    the host through a veth (tried for real); otherwise why not."""
    if not sys.platform.startswith("linux") or shutil.which("ip") is None:
        return "needs Linux with iproute2 (`ip`)"
    probe = ("import socket,sys; socket.create_connection((sys.argv[1], int(sys.argv[2])), "
             "timeout=3).close()")
    try:
        with veth_namespace() as ns, socket.socket() as srv:
            srv.bind((ns.host_ip, 0))
            srv.listen()
            r = subprocess.run(["ip", "netns", "exec", ns.name, sys.executable, "-c", probe,
                                ns.host_ip, str(srv.getsockname()[1])],
                               capture_output=True, text=True, timeout=20)
            if r.returncode != 0:
                return f"no TCP through the veth: {r.stderr.strip()[-200:]}"
    except (NetnsError, OSError, subprocess.TimeoutExpired) as exc:
        return f"cannot create a network namespace with a veth pair: {exc}"
    return None


class NetnsFleet(Fleet):
    """A fleet whose router also listens on ``endpoint`` (the veth's host address) and whose
    agent ``agent`` runs inside namespace ``ns``, connected through the veth.  Everything else
    stays on 127.0.0.1."""

    def __init__(self, *args: Any, ns: Netns, agent: int, endpoint: str, **kw: Any) -> None:
        super().__init__(*args, **kw)
        self.ns, self.agent, self.endpoint = ns, agent, endpoint

    def _start(self, name: str, argv: list[str]) -> Any:
        if name == "router":
            argv = [*argv, "--listen", self.endpoint]
        elif name == f"agent-{self.agent}":
            argv = ["deploy.faults", "netns-exec", self.ns.name, *argv, "--connect", self.endpoint]
        return super()._start(name, argv)


def _netns_exec(argv: Sequence[str]) -> int:
    """``netns-exec NS MODULE ARGS...``: become ``python -m MODULE ARGS...`` inside ``NS``
    (same PID, so the launcher's readiness probe and signals still reach it)."""
    if len(argv) < 2:
        print("usage: python -m deploy.faults netns-exec NS MODULE [ARGS...]", file=sys.stderr)
        return 2
    ns, *cmd = argv
    os.execvp("ip", ["ip", "netns", "exec", ns, sys.executable, "-m", *cmd])
    return 1  # not reached


def still_check(rec: RunRecord, agent: int, t0: float, t1: float, name: str) -> Check:
    track = [(t, x, y, 0.0) for t, x, y in rec.observer.poses.get(agent, []) if t0 <= t <= t1]
    vmax = max((v for _, v in speeds(track)), default=math.nan)
    return Check(name, math.isfinite(vmax) and vmax < 0.1,
                 f"vehicle {agent}: max horizontal speed over [{t0:.1f}, {t1:.1f}] s "
                 f"{vmax:.3f} m/s (< 0.1)")


def agent_netns(seed: int, out: Path, base: RunRecord) -> FaultResult:
    """Agent 3 in its own network namespace; its veth taken down for 3 s."""
    victim, t0, t1 = 3, FAULT_T, FAULT_T + 3.0
    params = f"agent {victim} in its own netns, veth down [{t0:.0f}, {t1:.0f}) s"
    start = time.monotonic()
    reason = netns_capability()
    if reason is not None:
        return FaultResult("agent_netns", params, "skip", math.nan, None, 0,
                           f"skipped: {reason}", (), time.monotonic() - start)
    import functools

    with veth_namespace() as ns:
        with socket.socket() as s:
            s.bind((ns.host_ip, 0))
            endpoint = f"tcp/{ns.host_ip}:{s.getsockname()[1]}"
        make = functools.partial(NetnsFleet, ns=ns, agent=victim, endpoint=endpoint)
        rec = run_fleet("agent_netns", fault_config(seed), out, make_fleet=make, actions=[
            Action(t0, "down", lambda f, r: set_link(ns, False)),
            Action(t1, "up", lambda f, r: set_link(ns, True)),
        ])
    others = [i for i in range(1, rec.n + 1) if i != victim]
    rates = {i: ride_out(rec, i, t0 + 0.5, t1) for i in others}
    circling = all(r >= 0.8 * w for r, w in rates.values())
    back = [t for t in rec.observer.accesses.get(victim, []) if t >= t1]
    rec_s = recovery_time(rec.series(), t0, t1, rec.n, rec.cfg.fleet.d_star, TOL)
    left = [t for t in rec.events(victim - 1, "neighbour_left") if t >= t0]
    checks = [
        still_check(rec, victim, t0 + 0.6, t1, "vehicle_held"),
        Check("others_circling", circling, "angular speed vs last omega: " + ", ".join(
            f"{i}: {r:.2f}/{w:.2f}" for i, (r, w) in rates.items())),
        Check("recovered", bool(back) and math.isfinite(rec_s),
              f"agent {victim}'s first access after the cut at {fmt(back[0] if back else None)}"
              f" s; formation back {fmt(rec_s)} s after the link came up"),
    ]
    notes = [f"first access {fmt(back[0] - t1 if back else None)} s after link up",
             "vehicle held by the radio watchdog", "liveliness "
             + ("lost" if left else "kept (Zenoh lease 10 s > cut)")]
    return finish("agent_netns", params, rec, base, checks, notes, rec_s,
                  wall_s=time.monotonic() - start)


# --------------------------------------------------------------------------- radio link


def world_vehicle(rec: RunRecord, i: int, key: str) -> Any:
    return rec.processes.get("world", {}).get("vehicles", {}).get(str(i), {}).get(key)


def radio_loss(seed: int, out: Path, base: RunRecord) -> FaultResult:
    """Radio <-> vehicle MAVLink: 30 % loss and 100 ms delay each way, the whole run."""
    cfg = fault_config(seed, {"links.mavlink.loss_p": "0.3", "links.mavlink.delay_s": "0.1"})
    rec = run_fleet("radio_loss", cfg, out)
    holds = {i: (world_vehicle(rec, i, "watchdog_holds"), world_vehicle(rec, i, "watchdog_lands"))
             for i in range(1, rec.n + 1)}
    vals = rec.processes.get("radio-radio0", {}).get("values", {})
    sent = sum(vals.get(f"linkmodel.{k}.sent", 0) for k in ("mavlink_out", "mavlink_in"))
    dropped = sum(vals.get(f"linkmodel.{k}.dropped", 0) for k in ("mavlink_out", "mavlink_in"))
    t1 = rec.marks["stop"]
    ang = window_errors(rec.series(), t1 - TAIL_S, t1, rec.n, 0.9)
    checks = [
        Check("kept_flying", all(la == 0 for _, la in holds.values()),
              f"vehicle watchdog (holds, lands) per vehicle {holds}: no landing"),
        Check("drops_counted", dropped > 0, f"MAVLink link model dropped {dropped} of {sent}"),
        Check("spacing_kept", ang is not None and ang[1] < LOOSE * TWO_PI / rec.n,
              f"last {TAIL_S:.0f} s p90 |beta-2pi/N| {fmt(ang[1] if ang else None, '.3f')} rad "
              f"(< {LOOSE:.0%}); p90 |dist-D*| {fmt(ang[0] if ang else None, '.3f')} m"),
    ]
    notes = [f"dropped {dropped / max(sent, 1):.0%} of {sent} MAVLink frames",
             f"{sum(h for h, _ in holds.values())} watchdog holds, no landing",
             f"formed ({LOOSE:.0%}) from t = {fmt(converge_time(rec, LOOSE), '.1f')} s"]
    return finish("radio_loss", "links.mavlink loss_p=0.3, delay 100 ms", rec, base, checks,
                  notes, tol=LOOSE)


def radio_cut(seed: int, out: Path, base: RunRecord) -> FaultResult:
    """Radio <-> vehicle MAVLink cut completely for 3 s (every vehicle)."""
    t0, t1 = FAULT_T, FAULT_T + 3.0
    cfg = fault_config(seed, {"links.mavlink.partitions": f"[[{t0}, {t1}]]"})
    rec = run_fleet("radio_cut", cfg, out, poses=True)
    alt = cfg.vehicles.altitude_m
    hold, land, lost, knows, again, up = {}, {}, {}, {}, {}, {}
    for i in range(1, rec.n + 1):
        track = rec.probe.poses.get(i, [])
        hold[i] = first_still(track, t0) - t0
        land[i] = first_below(track, t0, alt - 0.05) - t0
        st = [s for s in rec.probe.status if s.agent == i]
        lost[i] = any(not s.link_ok for s in st if t0 <= s.t <= t1 + 0.5)
        ev = [t for t, a, k, d in rec.observer.events if a == i and t >= t0 and (
              k == "vehicle_held" or (k == "vehicle" and "mode=OFFBOARD" not in d))]
        knows[i] = ev[0] - t0 if ev else math.nan
        back = [s.t for s in st if s.t > t1 and s.mode == "OFFBOARD" and s.armed]
        again[i] = back[0] - t1 if back else math.nan
        high = [t for t, _, _, z in track if t > t1 + 0.5 and z > alt - 0.05]
        up[i] = high[0] - t1 if high else math.nan
    counters = {i: (world_vehicle(rec, i, "watchdog_holds"),
                    world_vehicle(rec, i, "watchdog_lands")) for i in range(1, rec.n + 1)}
    rec_s = recovery_time(rec.series(), t0, t1, rec.n, cfg.fleet.d_star, TOL)

    def show(d: Mapping[int, float]) -> str:
        return ", ".join(f"{i}: {fmt(v)}" for i, v in d.items())

    checks = [
        Check("hold_after_0.5s", all(0.4 <= v <= 0.75 for v in hold.values()),
              f"vehicle stops [s after the cut] {show(hold)} (expected 0.5, +<=0.25)"),
        Check("land_after_2s", all(1.9 <= v <= 2.4 for v in land.values()),
              f"descent below {alt - 0.05:.2f} m [s after the cut] {show(land)} "
              "(expected 2.0 + 0.1 for 5 cm at 0.5 m/s)"),
        Check("watchdog_counted", all((h or 0) >= 1 and (la or 0) >= 1
                                      for h, la in counters.values()),
              f"world (holds, lands) per vehicle {counters}"),
        Check("link_loss_reported", all(lost.values()),
              f"VehicleStatus link_ok=False seen during the cut: {lost}"),
        Check("agent_knows", all(math.isfinite(v) for v in knows.values()),
              f"first 'vehicle_held' or non-OFFBOARD 'vehicle' event [s after the cut] "
              f"{show(knows)}"),
        Check("vehicles_back", all(math.isfinite(v) for v in again.values())
              and all(math.isfinite(v) for v in up.values()),
              f"OFFBOARD again [s after the link returned] {show(again)}; back at altitude "
              f"{show(up)}"),
        Check("formation_back", math.isfinite(rec_s),
              f"formation back {fmt(rec_s)} s after the link returned"),
    ]
    notes = [f"stop {fmt(min(hold.values()))}-{fmt(max(hold.values()))} s, descent "
             f"{fmt(min(land.values()))}-{fmt(max(land.values()))} s after cut",
             f"agents told {fmt(max(knows.values()))} s after cut",
             f"OFFBOARD again {fmt(max(again.values()))} s after link return"]
    return finish("radio_cut", f"links.mavlink partitions [[{t0:.0f}, {t1:.0f}]] (all vehicles)",
                  rec, base, checks, notes, rec_s)


# --------------------------------------------------------------------------- motion capture


def mocap(seed: int, out: Path, base: RunRecord) -> FaultResult:
    """Mocap noise 1 cm, 30 % of frames dropped, and 400 ms gaps every 2.5 s from t = 4 s."""
    gaps = [[t, t + 0.4] for t in (4.0, 6.5, 9.0, 11.5)]
    cfg = fault_config(seed, {"sensors.mocap_noise_std_m": "0.01",
                              "sensors.mocap_dropout_p": "0.3",
                              "links.mocap.partitions": json.dumps(gaps)})
    rec = run_fleet("mocap", cfg, out)
    t_end = rec.marks["stop"]

    def x_err(t0: float, t1: float) -> float:
        return max((math.hypot(m.x_hat - cfg.target.x, m.y_hat - cfg.target.y)
                    for m, _ in rec.probe.telemetry if t0 <= m.t <= t1), default=math.nan)

    run_err, tail_err = x_err(3.0, t_end), x_err(t_end - TAIL_S, t_end)
    betas = [m.beta_hat for m, _ in rec.probe.telemetry if m.t >= 3.0]
    in_range = bool(betas) and all(0.0 <= b < TWO_PI for b in betas)
    main = rec.processes.get("world", {}).get("main", {})
    dropped, cut = main.get("mocap.dropped", 0), main.get("link.mocap.dropped_partition", 0)
    checks = [
        Check("estimates_bounded", run_err < 0.35 and tail_err < TOL * cfg.fleet.d_star
              and in_range,
              f"max |x_hat - x| from t = 3 s {run_err:.3f} m (< 0.35: a 0.4 s gap "
              "dead-reckoned along the tangent is ~0.3 m off), in the last "
              f"{TAIL_S:.0f} s {tail_err:.3f} m (< {TOL * cfg.fleet.d_star:.2f}, the formation's"
              f" distance tolerance); beta_hat in [0, 2pi): {in_range}"),
        Check("gaps_seen", dropped > 0 and cut > 0,
              f"world dropped {dropped} frames at random and {cut} in the gaps"),
    ]
    rec_s = recovery_time(rec.series(), gaps[0][0], gaps[-1][1], rec.n, cfg.fleet.d_star, TOL)
    notes = [f"x_hat off by up to {run_err:.2f} m in the gaps, {tail_err:.3f} m at the end",
             f"formed (10 %) from t = {fmt(converge_time(rec), '.1f')} s"]
    return finish("mocap", "sensors.mocap_noise_std_m=0.01, mocap_dropout_p=0.3, "
                  "links.mocap gaps 0.4 s at t=4, 6.5, 9, 11.5 s", rec, base, checks, notes,
                  rec_s)


# --------------------------------------------------------------------------- clocks


OFFSETS: dict[int, float] = {2: 0.06, 4: -0.04}


class Angles:
    """Interpolated true angles θ_i(t) [rad, unwrapped] about the target from the poses."""

    def __init__(self, rec: RunRecord) -> None:
        self.n = rec.n
        self.ts: dict[int, np.ndarray] = {}
        self.th: dict[int, np.ndarray] = {}
        tx, ty = rec.target
        for i, ps in rec.observer.poses.items():
            arr = np.array(ps)
            self.ts[i] = arr[:, 0]
            self.th[i] = np.unwrap(np.arctan2(arr[:, 2] - ty, arr[:, 1] - tx))

    def beta(self, i: int, t: float) -> float:
        """β_i(t): the counterclockwise angle from agent i to agent i + 1, in [0, 2π)."""
        j = i % self.n + 1
        a = np.interp(t, self.ts[i], self.th[i])
        b = np.interp(t, self.ts[j], self.th[j])
        return float((b - a) % TWO_PI)


def beta_bias(rec: RunRecord, t0: float) -> tuple[dict[int, float], dict[int, float], float]:
    """Over accesses after t0 (true time): per agent, mean (β̂_i − β_i) and mean
    (β_i − 2π/N); and the mean ω announced."""
    ang = Angles(rec)
    est, true, omegas = {}, {}, []
    for i in range(1, rec.n + 1):
        d = rec.offsets.get(i, 0.0)
        acc = [a for a in rec.probe.accesses.get(i, []) if a.t - d >= t0 and a.beta_hat is not None]
        errs = [a.beta_hat - ang.beta(i, a.t - d) for a in acc if a.beta_hat is not None]
        devs = [ang.beta(i, a.t - d) - TWO_PI / rec.n for a in acc]
        omegas += [a.omega for a in acc]
        est[i] = float(np.mean(errs)) if errs else math.nan
        true[i] = float(np.mean(devs)) if devs else math.nan
    return est, true, float(np.mean(omegas)) if omegas else math.nan


def offsets_of(rec: RunRecord) -> dict[int, float]:
    """Each agent's clock offset estimated from its telemetry stamps vs their arrival here."""
    return {i: estimate_offset([(m.t, arr) for m, arr in rec.probe.telemetry if m.agent == i])
            for i in range(1, rec.n + 1)}


def clock_offset(seed: int, out: Path, base: RunRecord) -> FaultResult:
    """Agents' clocks skewed by tens of ms (``--clock-offset``): the bias of β̂ and of the
    formation with ``clock.sync`` off, then the mitigation: the same skew with the agents
    synchronising to the world's clock before t = 0 (agent/clock_sync.py)."""
    start = time.monotonic()
    n = N
    delta = {i: OFFSETS.get(i, 0.0) for i in range(1, n + 1)}
    args = {i: ["--clock-offset", repr(d)] for i, d in OFFSETS.items()}
    rec = run_fleet("clock_offset", fault_config(seed, {"clock.sync": "false"}), out,
                    agent_args=args, offsets=OFFSETS)
    t_from = rec.marks["stop"] - 2 * TAIL_S
    est, true, omega = beta_bias(rec, t_from)
    b_est, b_true, _ = beta_bias(base, t_from)
    pred = {i: omega * (delta[i] - delta[i % n + 1]) for i in range(1, n + 1)}
    seen = offsets_of(rec)  # the launcher's view of the skew, from the telemetry stamps
    rec2 = run_fleet("clock_offset_synced", fault_config(seed), out, agent_args=args)
    clocks = {i: rec2.agent_metrics(i).get("clock", {}) for i in range(1, n + 1)}
    theta = {i: float(c.get("offset_s", math.nan)) for i, c in clocks.items()}
    residual = {i: delta[i] + theta[i] for i in range(1, n + 1)}  # what sync left over
    rec2.offsets = {i: r for i, r in residual.items() if math.isfinite(r)}
    est2, true2, _ = beta_bias(rec2, t_from)
    def worst(d: Mapping[int, float]) -> float:
        return max(abs(v) for v in d.values())

    def show(d: Mapping[int, float], spec: str = "+.3f") -> str:
        return ", ".join(f"{i}: {v:{spec}}" for i, v in d.items())

    checks = [
        Check("beta_hat_bias", worst(est) > worst(b_est) + 0.05,
              f"mean beta_hat - beta [rad] per agent {show(est)}; baseline {show(b_est)}; "
              f"naive omega*(d_i - d_j) {show(pred)} (omega {omega:.3f})"),
        Check("formation_bias", worst(true) > worst(b_true) + 0.05,
              f"mean beta - 2pi/N [rad] {show(true)}; baseline {show(b_true)}; skewed run "
              + formation_check(rec, TOL).detail),
        Check("offsets_estimated",
              all(c.get("synced") for c in clocks.values())
              and all(abs(r) < 0.002 for r in residual.values()),
              f"agents' own offsets to the world's clock [s] {show(theta, '+.4f')} (true skew "
              f"{show(delta, '+.3f')}; left over {show(residual, '+.4f')}, < 2 ms); the "
              f"launcher saw {show(seen, '+.4f')} in the unsynchronised run"),
        Check("mitigated", worst(est2) <= 0.25 * worst(est) and worst(true2) <= 0.25 * worst(true)
              and worst(est2) <= worst(b_est) + 0.05,
              f"synchronised (at least 4x smaller, within 0.05 rad of the baseline): "
              f"beta_hat - beta {show(est2)}, beta - 2pi/N {show(true2)}"),
    ]
    data2, lost2 = data_check(rec2)
    proc2 = process_check(rec2)
    checks += [Check("data_synced_run", data2.ok, data2.detail),
               Check("processes_synced_run", proc2.ok, proc2.detail)]
    notes = [f"beta_hat bias up to {worst(est):.3f} rad unsynchronised (baseline "
             f"{worst(b_est):.3f}; naive omega*delta {worst(pred):.3f})",
             f"agents synchronised within {worst(residual) * 1e3:.2f} ms",
             f"then: {worst(est2):.3f} rad"]
    res = finish("clock_offset", "--clock-offset agent 2 +60 ms, agent 4 -40 ms; clock.sync "
                 "off, then on", rec, base, checks, notes,
                 wall_s=time.monotonic() - start,
                 mission=formation_check(rec2, TOL, "formation_synced_run"))
    return FaultResult(res.fault, res.parameters, res.outcome, res.recovery_s,
                       res.extra_accesses, res.data_lost + lost2, res.notes, res.checks,
                       res.wall_s, res.run_dir)


# --------------------------------------------------------------------------- bad configuration


def _procs_mentioning(text: str) -> list[int]:
    import psutil

    out = []
    for p in psutil.process_iter(["cmdline", "status"]):
        with contextlib.suppress(psutil.Error):
            if p.info["status"] != psutil.STATUS_ZOMBIE and any(
                text in part for part in (p.info["cmdline"] or [])
            ):
                out.append(p.pid)
    return out


def run_up(args: Sequence[str], out: Path, timeout: float) -> tuple[int | None, str, list[int]]:
    """``circumnav up ARGS --out OUT`` as a child: (exit status, stderr, PIDs of processes
    still running that belong to it).  On a timeout it gets SIGINT, then SIGKILL."""
    import signal

    out.mkdir(parents=True, exist_ok=True)
    cmd = [sys.executable, "-m", "deploy.cli", "up", *args, "--out", str(out)]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    try:
        _, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.send_signal(signal.SIGINT)
        try:
            _, err = proc.communicate(timeout=30)
        except subprocess.TimeoutExpired:
            proc.kill()
            _, err = proc.communicate()
        err = f"(timed out after {timeout:.0f} s) " + err
    left = _procs_mentioning(str(out))
    for pid in left:  # ours (their command line names our run folder): do not leak them
        with contextlib.suppress(ProcessLookupError):
            os.kill(pid, signal.SIGKILL)
    return proc.returncode, err, left


BAD_CONFIGS: tuple[tuple[str, str, str], ...] = (
    # (case, TOML text or "--set K=V" overrides, the key the message must name)
    ("unknown key", "[fleet]\nkapa = 1.0\n", "fleet.kapa"),
    ("negative gain", "--set fleet.kappa=-1.0", "fleet.kappa"),
    ("zero gain", "--set fleet.alpha=0", "fleet.alpha"),
    ("N < 2", "--set fleet.n=1", "fleet.n"),
    ("D* <= 0", "--set fleet.d_star=0.0", "fleet.d_star"),
    ("duplicate ports", "--set zenoh.router=tcp/127.0.0.1:{p} --set vehicles.base_port={p}",
     "vehicles.base_port"),
)


def _case_check(case: str, key: str, rc: int | None, err: str, left: list[int],
                out: Path) -> Check:
    named = re.search(rf"{re.escape(key)} = .+: expected .+", err) is not None
    started = [p.name for p in out.iterdir()] if out.exists() else []
    ok = rc == 2 and named and not left and not started
    line = err.strip().splitlines()[-1] if err.strip() else "(no message)"
    return Check(case, ok, f"exit {rc}; {line[:160]!r}; run folders {started or 'none'}; "
                 f"processes left {left or 'none'}")


def bad_config(seed: int, out: Path, base: RunRecord | None = None) -> FaultResult:
    """``circumnav up`` with each bad configuration: exit 2, a message naming the key and the
    expected value, nothing started."""
    start = time.monotonic()
    root = out / "bad_config"
    shutil.rmtree(root, ignore_errors=True)
    checks = []
    for k, (case, spec, key) in enumerate(BAD_CONFIGS):
        case_out = root / f"case{k}"
        case_out.mkdir(parents=True)
        if spec.startswith("--set"):
            args = spec.format(p=free_port()).split()
        else:
            path = case_out.parent / f"case{k}.toml"
            path.write_text(spec)
            args = [str(path)]
        rc, err, left = run_up([*args, "--duration", "1", "--quiet", "--no-recording"],
                               case_out, timeout=60)
        checks.append(_case_check(case, key, rc, err, left, case_out))
    ok = sum(c.ok for c in checks)
    return FaultResult("bad_config", "unknown key, kappa<0, alpha=0, n=1, D*=0, duplicate port",
                       outcome_of(checks), math.nan, None, 0,
                       f"{ok}/{len(checks)} cases: exit 2, key named, nothing started",
                       tuple(checks), time.monotonic() - start, str(root))


def missing_vehicle(seed: int, out: Path, base: RunRecord | None = None) -> FaultResult:
    """``circumnav up`` with a real vehicle whose URI answers nothing (a bound, silent UDP
    port): the radio must fail clearly, and ``up`` must exit 2 naming the key."""
    start = time.monotonic()
    root = out / "missing_vehicle"
    shutil.rmtree(root, ignore_errors=True)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as silent:
        silent.bind(("127.0.0.1", 0))  # nothing is ever answered from here
        uri = f"udpout:127.0.0.1:{silent.getsockname()[1]}"
        args = ["--set", "fleet.n=2", "--set", f"fleet.name=miss{free_port()}",
                "--set", f"zenoh.router=tcp/127.0.0.1:{free_port()}",
                "--set", f"vehicles.base_port={free_udp_block(2)}",
                "--set", f'vehicles.real=[{{agent = 1, uri = "{uri}"}}]',
                "--duration", "1", "--quiet", "--no-recording"]
        rc, err, left = run_up(args, root, timeout=90)
    logs = list(root.glob("*/logs/radio-*.log"))
    radio_log = logs[0].read_text(errors="replace") if logs else ""
    failed = re.search(r"agent 1: offboard start-up failed: .*", radio_log)
    key = "vehicles.real[0].uri"
    named = re.search(rf"{re.escape(key)} = .+: expected .+", err) is not None
    checks = [
        Check("radio_reports", failed is not None,
              f"radio log: {failed.group(0)[:120] if failed else 'no start-up failure logged'}"),
        Check("up_exit_2", rc == 2, f"circumnav up exited {rc}"),
        Check("key_named", named, f"a line '{key} = ...: expected ...' on stderr: {named}"),
        Check("nothing_left", not left, f"processes left {left or 'none'}"),
    ]
    return FaultResult("missing_vehicle", f"vehicles.real[0].uri = {uri} (silent)",
                       outcome_of(checks), math.nan, None, 0,
                       "radio logs the failure" if failed else "radio silent",
                       tuple(checks), time.monotonic() - start, str(root))


# =========================================================================== the suite


Scenario = Callable[[int, Path, RunRecord], FaultResult]

SCENARIOS: dict[str, tuple[Scenario, bool]] = {
    # name: (function, needs the baseline run)
    "cloud_loss": (cloud_loss, True),
    "cloud_burst": (cloud_burst, True),
    "cloud_kill": (cloud_kill, True),
    "agent_restart": (agent_restart, True),
    "agent_partition": (agent_partition, True),
    "agent_netns": (agent_netns, True),
    "radio_loss": (radio_loss, True),
    "radio_cut": (radio_cut, True),
    "mocap": (mocap, True),
    "clock_offset": (clock_offset, True),
    "bad_config": (bad_config, False),  # type: ignore[dict-item]
    "missing_vehicle": (missing_vehicle, False),  # type: ignore[dict-item]
}


def run_suite(
    out: Path, seed: int = SEED, only: Sequence[str] = (), progress: bool = True
) -> list[FaultResult]:
    """Run the scenarios (``only``: a subset, by name) after one baseline run if any needs
    it; returns the rows, the baseline's first."""
    names = list(only) or list(SCENARIOS)
    unknown = [x for x in names if x not in SCENARIOS]
    if unknown:
        raise ValueError(f"unknown scenarios {unknown}: expected some of {list(SCENARIOS)}")
    rows: list[FaultResult] = []
    base: RunRecord | None = None
    if any(SCENARIOS[x][1] for x in names):
        base = run_baseline(seed, out)
        rows.append(baseline_row(base))
        if progress:
            print(f"baseline: {rows[-1].outcome} ({base.wall_s:.0f} s)", flush=True)
    for name in names:
        fn, _ = SCENARIOS[name]
        row = fn(seed, out, base)  # type: ignore[arg-type]
        rows.append(row)
        if progress:
            print(f"{name}: {row.outcome} ({row.wall_s:.0f} s)", flush=True)
            for c in row.failed():
                print(f"  FAILED {c.name}: {c.detail}", flush=True)
    return rows


BEGIN, END = "<!-- faults-table:begin -->", "<!-- faults-table:end -->"


def table_block(rows: Sequence[FaultResult], command: str) -> str:
    wall = sum(r.wall_s for r in rows)
    return (f"{BEGIN}\nProduced by `{command}` ({time.strftime('%Y-%m-%d')}, "
            f"{wall:.0f} s wall clock):\n\n{format_table(rows)}\n{END}")


def write_doc(path: Path, block: str) -> None:
    """Replace the table between the markers of ``path`` (append it if there are none)."""
    text = path.read_text() if path.exists() else ""
    if BEGIN in text and END in text:
        head, rest = text.split(BEGIN, 1)
        text = head + block + rest.split(END, 1)[1]
    else:
        text = text + ("\n" if text else "") + block + "\n"
    path.write_text(text)


def main(out: Path, seed: int = SEED, only: Sequence[str] = (), doc: Path | None = None) -> int:
    """``circumnav faults``: run, print the table, write ``out/faults.md`` and
    ``out/faults.json`` (and the table into ``doc``); exit 1 if a scenario failed, 2 for an
    unknown scenario name."""
    unknown = [x for x in only if x not in SCENARIOS]
    if unknown:
        print(f"error: --only {unknown[0]}: expected one of {', '.join(SCENARIOS)}",
              file=sys.stderr)
        return 2
    out.mkdir(parents=True, exist_ok=True)
    rows = run_suite(out, seed, only)
    command = "circumnav faults" + "".join(f" --only {x}" for x in only) + (
        f" --seed {seed}" if seed != SEED else "")
    block = table_block(rows, command)
    print()
    print(format_table(rows))
    (out / "faults.md").write_text(block + "\n")
    (out / "faults.json").write_text(json.dumps([_row_json(r) for r in rows], indent=1))
    if doc is not None:
        write_doc(doc, block)
    return 1 if any(r.outcome == "fail" for r in rows) else 0


def _row_json(r: FaultResult) -> dict[str, Any]:
    return {
        "fault": r.fault, "parameters": r.parameters, "outcome": r.outcome,
        "recovery_s": r.recovery_s if math.isfinite(r.recovery_s) else None,
        "extra_accesses": r.extra_accesses, "data_lost": r.data_lost, "notes": r.notes,
        "wall_s": round(r.wall_s, 1), "run_dir": r.run_dir,
        "checks": [{"name": c.name, "ok": c.ok, "detail": c.detail} for c in r.checks],
    }


if __name__ == "__main__":
    if sys.argv[1:2] == ["netns-exec"]:
        raise SystemExit(_netns_exec(sys.argv[2:]))
    print("usage: python -m deploy.faults netns-exec NS MODULE [ARGS...]  "
          "(the suite itself: circumnav faults)", file=sys.stderr)
    raise SystemExit(2)

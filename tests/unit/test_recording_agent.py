"""What an agent's process puts in the recording, read back with rerun's own reader: x̂ (9a)
at each measurement with the line to the pose, the bearing arrow and the D* circle; ω, β̂,
τ_next at each access.  The shells fly over the in-memory fake net of test_agent_shell.

``python -m tests.unit.test_recording_agent`` prints the per-turn cost of the agent's loop
(a pose handled, a tick, the recording's share) with the recording on and off."""

from __future__ import annotations

import math
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from rerun.chunk import RrdReader

from agent.core.estimates import target_estimate
from agent.process import AgentProcess
from deploy.base import wire
from deploy.base.config import load_config
from deploy.base.inbox import Inbox
from deploy.base.recording import CIRCLE_SEGMENTS, Recording
from tests.unit.test_agent_shell import fleet

AGENT = 2


class _Clock:
    def __init__(self) -> None:
        self.t = 0.0

    def now(self) -> float:
        return self.t


def _columns(rrd: Path, path: str) -> dict[str, list[Any]]:
    """Every column of entity ``path`` in ``rrd``, rows of all its chunks in time order."""
    rows: list[tuple[float, dict[str, Any]]] = []
    for chunk in RrdReader(rrd).stream():
        if chunk.entity_path != "/" + path:
            continue
        batch = chunk.to_record_batch()
        names = [n for n in batch.schema.names if ":" in n]
        times = [t.total_seconds() for t in batch.column("mission").to_pylist()]
        cols = {n: batch.column(n).to_pylist() for n in names}
        rows += [(t, {n: cols[n][k] for n in names}) for k, t in enumerate(times)]
    rows.sort(key=lambda r: r[0])
    out: dict[str, list[Any]] = {"t": [t for t, _ in rows]}
    for _, row in rows:
        for n, v in row.items():
            out.setdefault(n, []).append(v)
    return out


def _close(got: Any, expected: Any) -> None:
    """Equal to rerun's float32 (positions, vectors) [m]."""
    np.testing.assert_allclose(np.asarray(got, float), np.asarray(expected, float), atol=1e-5)


def _process(shell: Any, rec: Recording) -> AgentProcess:
    cfg = load_config(None, {"fleet.name": '"f"'})  # D* = 1 m, target altitude 1 m
    return AgentProcess(cfg, shell, shell.transport, Inbox(), _Clock(), rec)


@pytest.fixture(scope="module")
def flown() -> Any:
    net = fleet("B")
    net.run(4.0)
    return net.shells[AGENT - 1]


def test_each_measurement_is_recorded_with_the_estimate_it_gave(flown):
    shell = flown
    assert shell.measurements and len(shell.measurements) == shell.core.counters.measurements
    for m in shell.measurements:  # (9a) with the pose the bearing was paired with
        assert m.x_hat == pytest.approx(target_estimate(m.y, m.phi, shell.params.d_star))
        assert math.hypot(*m.phi) == pytest.approx(1.0)
        assert m.z == 1.0  # the fake net's altitude


def test_the_agents_recording_holds_its_estimates_bearings_circles_and_accesses(tmp_path, flown):
    shell = flown
    rec = Recording(tmp_path, f"agent-{AGENT}", "rid")
    proc = _process(shell, rec)
    proc._record(4.0)
    proc._record(4.0)  # nothing twice
    rec.close()
    rrd = tmp_path / "rrd" / f"agent-{AGENT}.rrd"
    ms, n = shell.measurements, len(shell.measurements)
    x_hat = _columns(rrd, f"agents/{AGENT}/x_hat")
    assert x_hat["t"] == pytest.approx([m.t for m in ms])
    _close([p[0] for p in x_hat["Points3D:positions"]], [[*m.x_hat, 1.0] for m in ms])
    sight = _columns(rrd, f"agents/{AGENT}/sight")["LineStrips3D:strips"]
    _close([s[0] for s in sight], [[[*m.x_hat, 1.0], [*m.y, m.z]] for m in ms])
    arrows = _columns(rrd, f"agents/{AGENT}/bearing")
    _close([o[0] for o in arrows["Arrows3D:origins"]], [[*m.y, m.z] for m in ms])
    _close([v[0] for v in arrows["Arrows3D:vectors"]], [[*m.phi, 0.0] for m in ms])
    circles = _columns(rrd, f"agents/{AGENT}/circle")["LineStrips3D:strips"]
    assert len(circles) == n
    for (strip,), m in zip(circles, ms):  # D* about x̂, closed
        assert len(strip) == CIRCLE_SEGMENTS + 1
        _close(strip[0], strip[-1])
        radii = [math.hypot(x - m.x_hat[0], y - m.x_hat[1]) for x, y, _ in strip]
        _close(radii, [1.0] * len(strip))  # D* = 1 m
    accesses = shell.accesses
    assert accesses
    for name, value in (("omega", "omega"), ("tau_next", "tau_next")):
        got = _columns(rrd, f"{name}/{AGENT}")
        assert got["t"] == pytest.approx([a.t for a in accesses])
        assert [v[0] for v in got["Scalars:scalars"]] == pytest.approx(
            [getattr(a, value) for a in accesses]
        )
    interval = [v[0] for v in _columns(rrd, f"interval/{AGENT}")["Scalars:scalars"]]
    assert interval == pytest.approx([a.tau_next - a.t for a in accesses])
    events = [e[0] for e in _columns(rrd, f"events/agent-{AGENT}")["TextLog:text"]]
    assert sum(e.startswith("measurement") for e in events) == n
    assert sum(e.startswith("access") for e in events) == len(accesses)


# ------------------------------------------------------------------ the cost per turn
def _turns(recording: bool, seconds: float, tmp: Path) -> tuple[list[float], list[float]]:
    """Agent 2's loop over a flight of ``seconds`` on the fake net, per pose: the cost [s] up
    to its command (``AgentShell.on_pose``), and of the whole turn (the pose, the tick, the
    recording's share: what ``AgentProcess.run`` does per turn besides waiting)."""
    net = fleet("B")
    shell = net.shells[AGENT - 1]
    rec = Recording(tmp, f"agent-{AGENT}", "rid" if recording else None)
    timed = _Timed(_process(shell, rec), shell)
    net.shells[AGENT - 1] = timed  # type: ignore[call-overload]
    net.run(seconds)
    rec.close()
    return timed.to_command, timed.turns


class _Timed:
    """Stands for the shell in the fake net: each pose goes through the process's steps."""

    def __init__(self, proc: AgentProcess, shell: Any) -> None:
        self.proc, self.shell = proc, shell
        self.to_command: list[float] = []
        self.turns: list[float] = []

    def on_pose(self, now: float, pose: wire.Pose) -> None:
        start = time.perf_counter()
        self.proc.on_pose(now, pose, start)  # the command goes out in here
        commanded = time.perf_counter()
        self.shell.tick(now)
        if self.proc.rec.enabled:
            self.proc._record(now)
        self.to_command.append(commanded - start)
        self.turns.append(time.perf_counter() - start)

    def tick(self, now: float) -> None:
        pass  # ticked with its pose

    def on_reply(self, now: float, req_id: int, msg: Any) -> None:
        self.shell.on_reply(now, req_id, msg)


def _stats(costs: list[float]) -> str:
    v = sorted(costs)
    at = {q: 1e6 * v[int(q * (len(v) - 1))] for q in (0.5, 0.99, 0.999)}
    return (
        f"p50 {at[0.5]:5.1f}  p99 {at[0.99]:6.1f}  p99.9 {at[0.999]:6.1f}  max {1e6 * v[-1]:7.1f}"
    )


def main(seconds: float = 60.0) -> None:
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        for side in ("off", "on", "off", "on"):
            to_command, turns = _turns(side == "on", seconds, Path(tmp))
            print(f"recording {side:3} ({len(turns)} poses) [µs]")
            print(f"  pose -> command  {_stats(to_command)}")
            print(f"  whole turn       {_stats(turns)}")


if __name__ == "__main__":
    main(float(sys.argv[1]) if len(sys.argv) > 1 else 60.0)

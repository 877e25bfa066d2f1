"""The rerun recording's buffered streams: every sample reaches the process's .rrd file, with
its mission time, whether it went out in a full batch, because it aged, or at close; nothing
is sent before the process says it has time (``send_due``), up to a bound.  Levels plot as
steps; what the radio, the cloud and the launcher log lands under its documented path."""

import math
from pathlib import Path
from typing import Any

from rerun.chunk import RrdReader

from deploy.base.recording import (
    CIRCLE_SEGMENTS,
    SERIES_BATCH,
    SERIES_LIMIT,
    SERIES_MAX_AGE_S,
    STREAM_LEVELS,
    Recording,
    circle,
    record_ring,
    record_supervision,
    record_vehicle,
)


def _rows(rrd: Path, path: str, column: str = "Scalars:scalars") -> list[tuple[float, Any]]:
    """(mission time [s], value) of every row of entity ``path`` in ``rrd``, in time order
    (rows of one instant in the order they were logged)."""
    out = []
    for chunk in RrdReader(rrd).stream():
        if chunk.entity_path == "/" + path:
            batch = chunk.to_record_batch()
            times = batch.column("mission").to_pylist()
            values = batch.column(column).to_pylist()
            out += [(t.total_seconds(), v[0]) for t, v in zip(times, values, strict=True)]
    return sorted(out, key=lambda row: row[0])


def _series(rrd: Path, path: str) -> list[tuple[float, float]]:
    return _rows(rrd, path)


def test_every_sample_of_a_series_is_in_the_file(tmp_path: Path) -> None:
    rec = Recording(tmp_path, "radio-r", "rid")
    n = 2 * SERIES_BATCH + 23  # two full batches and a rest sent at close
    for k in range(n):
        rec.series(0.01 * k, "radio/r/cmd/1/vx", 0.5 * k)
        rec.series(0.01 * k, "radio/r/cmd/1/vy", -0.5 * k)
        rec.send_due(0.01 * k)
    rec.scalar(0.3, "one/scalar", 3.0)  # the per-sample log still works beside it
    rec.close()
    rrd = tmp_path / "rrd" / "radio-r.rrd"
    expected = [(round(0.01 * k, 6), 0.5 * k) for k in range(n)]
    got = [(round(t, 6), v) for t, v in _series(rrd, "radio/r/cmd/1/vx")]
    assert got == expected
    assert [v for _, v in _series(rrd, "radio/r/cmd/1/vy")] == [-v for _, v in expected]
    assert _series(rrd, "one/scalar") == [(0.3, 3.0)]


def test_a_sparse_series_goes_out_once_it_ages(tmp_path: Path) -> None:
    rec = Recording(tmp_path, "radio-r", "rid")
    sent: list[tuple[str, int]] = []
    send = rec._send

    def counting(path: str) -> None:
        sent.append((path, len(rec._streams[path][1])))
        send(path)

    rec._send = counting  # type: ignore[method-assign]
    for k in range(4):  # 0.4 s apart: the fourth sample is 1.2 s after the first
        rec.series(0.4 * k, "slow", float(k))
        rec.send_due(0.4 * k)
    assert SERIES_MAX_AGE_S <= 1.2 and sent == [("slow", 4)]
    rec.close()
    assert sent == [("slow", 4)]  # nothing left for close
    assert len(_series(tmp_path / "rrd" / "radio-r.rrd", "slow")) == 4


def test_nothing_is_sent_until_the_process_has_time(tmp_path: Path) -> None:
    rec = Recording(tmp_path, "agent-1", "rid")
    sent: list[int] = []
    send = rec._send

    def counting(path: str) -> None:
        sent.append(len(rec._streams[path][1]))
        send(path)

    rec._send = counting  # type: ignore[method-assign]
    for k in range(SERIES_BATCH + 5):  # due, but no send_due yet
        rec.series(0.01 * k, "omega/1", 0.1)
    assert sent == []
    rec.send_due(0.01 * SERIES_BATCH)
    assert sent == [SERIES_BATCH + 5]
    for k in range(SERIES_LIMIT):  # a process that never calls send_due stays bounded
        rec.series(1.0 + 1e-4 * k, "omega/1", 0.1)
    assert sent == [SERIES_BATCH + 5, SERIES_LIMIT]
    rec.close()


def test_points_and_notes_arrive_too(tmp_path: Path) -> None:
    rec = Recording(tmp_path, "agent-1", "rid")
    for k in range(12):
        rec.point(0.1 * k, "agents/1/position", (1.0 * k, 2.0, 0.5))
        rec.note(0.1 * k, "events/agent-1", f"access {k}")
    rec.close()
    rrd = tmp_path / "rrd" / "agent-1.rrd"
    points = _rows(rrd, "agents/1/position", "Points3D:positions")
    assert [p for _, p in points] == [[1.0 * k, 2.0, 0.5] for k in range(12)]
    notes = _rows(rrd, "events/agent-1", "TextLog:text")
    assert [n for _, n in notes] == [f"access {k}" for k in range(12)]


def test_recording_off_buffers_nothing(tmp_path: Path) -> None:
    rec = Recording(tmp_path, "radio-r", None)
    rec.series(0.0, "x", 1.0)
    rec.close()
    assert not rec.enabled and not (tmp_path / "rrd").exists()
    leftover: Any = rec._streams
    assert leftover == {}


def _texts(rrd: Path, path: str) -> list[tuple[float, str]]:
    return _rows(rrd, path, "TextLog:text")


def test_a_level_is_logged_only_when_it_changes_and_as_a_step(tmp_path: Path) -> None:
    rec = Recording(tmp_path, "radio-r", "rid")
    for t, v in ((0.0, 0.0), (1.0, 0.0), (2.0, 1.0), (3.0, 1.0), (4.0, 0.0)):
        rec.level(t, "vehicles/1/armed", v)
    rec.close()
    got = _series(tmp_path / "rrd" / "radio-r.rrd", "vehicles/1/armed")
    assert got == [(0.0, 0.0), (2.0, 0.0), (2.0, 1.0), (4.0, 1.0), (4.0, 0.0)]


def test_arrows_strips_and_what_holds_all_run_arrive(tmp_path: Path) -> None:
    rec = Recording(tmp_path, "agent-1", "rid")
    rec.arrow(0.5, "agents/1/bearing", (1.0, 2.0, 1.0), (0.0, -1.0, 0.0))
    rec.strip(0.5, "agents/1/sight", [(1.0, 2.0, 1.0), (1.0, 1.0, 1.0)])
    rec.static("world/target/circle", "LineStrips3D", [circle((0.0, 0.0), 2.0, 1.0)])
    rec.close()
    rrd = tmp_path / "rrd" / "agent-1.rrd"
    assert _rows(rrd, "agents/1/bearing", "Arrows3D:vectors") == [(0.5, [0.0, -1.0, 0.0])]
    assert _rows(rrd, "agents/1/sight", "LineStrips3D:strips") == [
        (0.5, [[1.0, 2.0, 1.0], [1.0, 1.0, 1.0]])
    ]
    (static,) = [c for c in RrdReader(rrd).stream() if c.entity_path == "/world/target/circle"]
    assert static.is_static and "mission" not in static.timeline_names
    (strip,) = static.to_record_batch().column("LineStrips3D:strips").to_pylist()[0]
    assert len(strip) == CIRCLE_SEGMENTS + 1
    assert all(abs(math.hypot(x, y) - 2.0) < 1e-6 and z == 1.0 for x, y, z in strip)


def test_a_loop_short_of_time_sends_the_oldest_due_stream_first(tmp_path: Path) -> None:
    rec = Recording(tmp_path, "agent-1", "rid")
    sent: list[str] = []
    send = rec._send

    def counting(path: str) -> None:
        sent.append(path)
        send(path)

    rec._send = counting  # type: ignore[method-assign]
    rec.series(0.2, "late", 1.0)
    rec.series(0.1, "early", 1.0)
    rec.series(1.05, "young", 1.0)
    rec.send_due(1.3, at_most=1)
    assert sent == ["early"]
    rec.send_due(1.3, at_most=1)
    assert sent == ["early", "late"]
    rec.send_due(1.3, at_most=1)  # "young" is not due yet
    assert sent == ["early", "late"]
    rec.close()


def test_a_vehicles_state_the_ring_and_the_supervision_land_under_their_paths(tmp_path) -> None:
    rec = Recording(tmp_path, "parts", "rid")
    record_vehicle(rec, 1.0, 3, False, "POSCTL", True, "waiting", "streaming")
    record_vehicle(rec, 2.0, 3, True, "OFFBOARD", True, "fresh", "ready")
    record_ring(rec, 0.0, 0, [1, 2, 3], [], [])
    record_ring(rec, 5.0, 1, [1, 2], [3], [])
    deaths = [{"t": 4.0, "role": "agent-3", "code": -9}]
    restarts = [{"t": 4.8, "role": "agent-3", "pid": 77, "ready_s": 0.7}]
    record_supervision(rec, deaths, restarts)
    rec.close()
    rrd = tmp_path / "rrd" / "parts.rrd"
    assert _series(rrd, "vehicles/3/armed") == [(1.0, 0.0), (2.0, 0.0), (2.0, 1.0)]
    assert [v for _, v in _series(rrd, "vehicles/3/offboard")] == [0.0, 0.0, 1.0]
    assert _series(rrd, "vehicles/3/link_ok") == [(1.0, 1.0)]  # unchanged: logged once
    stream = [v for _, v in _series(rrd, "vehicles/3/stream")]
    assert stream == [STREAM_LEVELS["waiting"], STREAM_LEVELS["waiting"], STREAM_LEVELS["fresh"]]
    status = _texts(rrd, "vehicles/3/status")
    assert status[-1] == (2.0, "armed=True mode=OFFBOARD link_ok=True stream=fresh startup=ready")
    assert _series(rrd, "cloud/ring/version") == [(0.0, 0.0), (5.0, 0.0), (5.0, 1.0)]
    assert _series(rrd, "cloud/ring/members") == [(0.0, 3.0), (5.0, 3.0), (5.0, 2.0)]
    assert _texts(rrd, "cloud/ring/changes")[-1] == (
        5.0,
        "version 1: members [1, 2] (left [3], let in [])",
    )
    assert _texts(rrd, "launcher/supervision") == [
        (4.0, "agent-3 died with exit code -9"),
        (4.8, "agent-3 restarted (pid 77), ready in 0.7 s"),
    ]
    assert _series(rrd, "launcher/deaths") == [(4.0, 1.0)]
    assert _series(rrd, "launcher/restarts") == [(4.8, 1.0)]


def test_a_restarted_process_keeps_its_predecessors_part(tmp_path: Path) -> None:
    first = Recording(tmp_path, "agent-3", "rid")
    first.scalar(1.0, "omega/3", 0.1)
    first.close()
    again = Recording(tmp_path, "agent-3", "rid")  # the same process started again
    again.scalar(5.0, "omega/3", 0.2)
    again.close()
    assert (first.path.name, again.path.name) == ("agent-3.rrd", "agent-3.1.rrd")
    assert _series(first.path, "omega/3") == [(1.0, 0.1)]
    assert _series(again.path, "omega/3") == [(5.0, 0.2)]

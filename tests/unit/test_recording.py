"""The rerun recording's buffered streams: every sample reaches the process's .rrd file, with
its mission time, whether it went out in a full batch, because it aged, or at close; nothing
is sent before the process says it has time (``send_due``), up to a bound."""

from pathlib import Path
from typing import Any

from rerun.chunk import RrdReader

from deploy.base.recording import SERIES_BATCH, SERIES_LIMIT, SERIES_MAX_AGE_S, Recording


def _rows(rrd: Path, path: str, column: str = "Scalars:scalars") -> list[tuple[float, Any]]:
    """(mission time [s], value) of every row of entity ``path`` in ``rrd``."""
    out = []
    for chunk in RrdReader(rrd).stream():
        if chunk.entity_path == "/" + path:
            batch = chunk.to_record_batch()
            times = batch.column("mission").to_pylist()
            values = batch.column(column).to_pylist()
            out += [(t.total_seconds(), v[0]) for t, v in zip(times, values, strict=True)]
    return sorted(out)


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

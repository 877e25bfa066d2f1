"""One rerun recording per run: every process logs into it under the same recording id and
saves its own ``<run-dir>/rrd/<name>.rrd`` headless; the launcher merges the files
(``rerun rrd merge``) into ``recording.rrd``.  Time is the ``mission`` timeline [s].

A call into rerun is not cheap where it matters: in a flying fleet of 5 here one ``log`` of a
point took 0.2-0.4 ms (p50), 2 ms (p99) and up to 42 ms, on the loops that answer the cloud
and stream setpoints.  So the streams (:meth:`Recording.series`, :meth:`~Recording.point`,
:meth:`~Recording.note`) are only buffered where they happen; :meth:`Recording.send_due`,
called by the process when nothing waits on it, sends each buffer in one ``send_columns``
once it holds :data:`SERIES_BATCH` samples or its oldest is :data:`SERIES_MAX_AGE_S` old
(~7 us per sample, against ~57 us for ``log`` of one scalar).  The recording holds the same
rows either way."""

from __future__ import annotations

from pathlib import Path
from typing import Any, Final

SERIES_BATCH: Final = 50
"""Samples of one stream sent to rerun together (one ``send_columns``)."""
SERIES_MAX_AGE_S: Final = 1.0
"""A stream's buffered samples are due once the oldest is this old [s of mission time], even
short of :data:`SERIES_BATCH`."""
SERIES_LIMIT: Final = 8 * SERIES_BATCH
"""A stream this long is sent at once, due or not (a process that never calls
:meth:`Recording.send_due` stays bounded)."""

_COLUMNS: Final = {  # stream kind -> the archetype's columns of its values
    "scalar": lambda rr, values: rr.Scalars.columns(scalars=values),
    "point": lambda rr, values: rr.Points3D.columns(positions=values),
    "text": lambda rr, values: rr.TextLog.columns(text=values),
}


class Recording:
    """A thin handle on a rerun RecordingStream (or a no-op when ``recording_id`` is None)."""

    def __init__(self, run_dir: Path, name: str, recording_id: str | None) -> None:
        self._rec: Any = None
        self._streams: dict[str, tuple[str, list[float], list[Any]]] = {}
        if recording_id is None:
            return
        import rerun as rr

        self.rr = rr
        (run_dir / "rrd").mkdir(parents=True, exist_ok=True)
        self._rec = rr.RecordingStream("circumnav", recording_id=recording_id)
        self._rec.save(str(run_dir / "rrd" / f"{name}.rrd"))

    @property
    def enabled(self) -> bool:
        return self._rec is not None

    def log(self, t: float, path: str, archetype_factory: Any, *args: Any, **kw: Any) -> None:
        """``log(t, "agents/1", "Points3D", [[x, y, z]])`` at once: archetype named by string so
        callers never import rerun when recording is off."""
        if self._rec is None:
            return
        self._rec.set_time("mission", duration=t)
        self._rec.log(path, getattr(self.rr, archetype_factory)(*args, **kw))

    def scalar(self, t: float, path: str, value: float) -> None:
        self.log(t, path, "Scalars", value)

    def text(self, t: float, path: str, text: str) -> None:
        self.log(t, path, "TextLog", text)

    def series(self, t: float, path: str, value: float) -> None:
        """One sample of the scalar stream ``path`` at mission time ``t``, buffered."""
        self._buffer("scalar", t, path, value)

    def point(self, t: float, path: str, xyz: tuple[float, float, float]) -> None:
        """One position of the point stream ``path`` at mission time ``t``, buffered."""
        self._buffer("point", t, path, xyz)

    def note(self, t: float, path: str, text: str) -> None:
        """One line of the text stream ``path`` at mission time ``t``, buffered."""
        self._buffer("text", t, path, text)

    def _buffer(self, kind: str, t: float, path: str, value: Any) -> None:
        if self._rec is None:
            return
        stream = self._streams.setdefault(path, (kind, [], []))
        if stream[0] != kind:
            raise ValueError(f"{path}: a {stream[0]} stream, not {kind}")
        stream[1].append(t)
        stream[2].append(value)
        if len(stream[1]) >= SERIES_LIMIT:
            self._send(path)

    def send_due(self, t: float) -> None:
        """Send every buffered stream that is due at mission time ``t`` (call it when nothing
        waits on the process)."""
        for path, (_, times, _) in self._streams.items():
            if times and (len(times) >= SERIES_BATCH or t - times[0] >= SERIES_MAX_AGE_S):
                self._send(path)

    def _send(self, path: str) -> None:
        kind, times, values = self._streams[path]
        rr = self.rr
        index = rr.TimeColumn("mission", duration=times)
        self._rec.send_columns(path, indexes=[index], columns=_COLUMNS[kind](rr, values))
        times.clear()
        values.clear()

    def close(self) -> None:
        """Send every buffered stream and flush the file."""
        if self._rec is not None:
            for path, (_, times, _) in self._streams.items():
                if times:
                    self._send(path)
            self._rec.flush()
            self._rec = None

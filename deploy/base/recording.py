"""One rerun recording per run: every process logs into it under the same recording id and
saves its own ``<run-dir>/rrd/<name>.rrd`` headless; the launcher merges the files into
``recording.rrd``.  Time is the ``mission`` timeline [s].

A rerun ``log`` costs up to milliseconds on loops that answer the cloud and stream setpoints,
so the streams (:meth:`Recording.series`, ``point``, ``note``) are only buffered where they
happen and :meth:`Recording.send_due` sends each in one ``send_columns`` once due.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Final

SERIES_BATCH: Final = 50  # samples of one stream sent together (one send_columns)
SERIES_MAX_AGE_S: Final = 1.0  # ... or once the oldest is this old [s, mission time]
SERIES_LIMIT: Final = 8 * SERIES_BATCH  # a stream this long is sent at once, due or not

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
        """``log(t, "agents/1", "Points3D", [[x, y, z]])`` at once (the archetype by name: callers
        never import rerun)."""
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
        """Send every buffered stream due at mission time ``t`` (when nothing waits)."""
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

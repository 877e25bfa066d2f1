"""One rerun recording per run: every process logs into it under the same recording id and
saves its own part ``<run-dir>/rrd/<name>.rrd`` (:func:`part_path`); the launcher merges the
parts into ``recording.rrd``.  Time is the ``mission`` timeline [s].  The entity paths and what
each holds: docs/VEHICLES.md, "Debugging a run".

A rerun ``log`` costs up to milliseconds on the hot loops, so the streams (``series``, ``level``,
``point``, ``arrow``, ``strip``, ``note``) are buffered where they happen and
:meth:`Recording.send_due` sends each in one ``send_columns`` once due.  A *level* is a
piecewise-constant scalar, logged at a change with both its old and new value so it plots as a
step.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Final

SERIES_BATCH: Final = 50  # samples of one stream sent together (one send_columns)
SERIES_MAX_AGE_S: Final = 1.0  # ... or once the oldest is this old [s, mission time]
SERIES_LIMIT: Final = 8 * SERIES_BATCH  # a stream this long is sent at once, due or not
CIRCLE_SEGMENTS: Final = 64  # straight pieces of a drawn circle
STREAM_LEVELS: Final = {"waiting": 0.0, "fresh": 1.0, "holding": 2.0, "stopped": 3.0}
"""``vehicles/<i>/stream``: the radio's command stream to the vehicle as a number."""

Vec3 = tuple[float, float, float]

_COLUMNS: Final = {  # stream kind -> the archetype's columns of its values
    "scalar": lambda rr, values: rr.Scalars.columns(scalars=values),
    "point": lambda rr, values: rr.Points3D.columns(positions=values),
    "text": lambda rr, values: rr.TextLog.columns(text=values),
    "strip": lambda rr, values: rr.LineStrips3D.columns(strips=values),
    "arrow": lambda rr, values: rr.Arrows3D.columns(
        origins=[o for o, _ in values], vectors=[v for _, v in values]
    ),
}


def circle(center: tuple[float, float], radius: float, z: float) -> list[Vec3]:
    """The circle of ``radius`` [m] about ``center`` in the plane at altitude ``z``, closed."""
    cx, cy = center
    step = 2.0 * math.pi / CIRCLE_SEGMENTS
    return [
        (cx + radius * math.cos(k * step), cy + radius * math.sin(k * step), z)
        for k in range(CIRCLE_SEGMENTS + 1)
    ]


def part_path(run_dir: Path, name: str) -> Path:
    """Where process ``name`` saves its part: ``rrd/<name>.rrd``, or for a process restarted
    in the same run ``rrd/<name>.<k>.rrd`` (k = 1, 2, ...), its predecessor's part kept."""
    folder = run_dir / "rrd"
    folder.mkdir(parents=True, exist_ok=True)
    path, k = folder / f"{name}.rrd", 0
    while path.exists():
        k += 1
        path = folder / f"{name}.{k}.rrd"
    return path


class Recording:
    """A thin handle on a rerun RecordingStream (or a no-op when ``recording_id`` is None).

    ``log``, ``static``, ``scalar`` and ``text`` log at once; ``series`` (scalars), ``level``,
    ``point``, ``arrow``, ``strip`` and ``note`` (text) buffer one sample of the stream ``path``
    at mission time ``t`` [s] for :meth:`send_due`."""

    def __init__(self, run_dir: Path, name: str, recording_id: str | None) -> None:
        self._rec: Any = None
        self._streams: dict[str, tuple[str, list[float], list[Any]]] = {}
        self._levels: dict[str, float] = {}  # the last value of each level stream
        if recording_id is None:
            return
        import rerun as rr

        self.rr = rr
        self.path = part_path(run_dir, name)
        self._rec = rr.RecordingStream("circumnav", recording_id=recording_id)
        self._rec.save(str(self.path))

    @property
    def enabled(self) -> bool:
        return self._rec is not None

    def log(self, t: float, path: str, archetype_factory: Any, *args: Any, **kw: Any) -> None:
        """``log(t, "agents/1", "Points3D", [[x, y, z]])`` (the archetype by name: callers never
        import rerun)."""
        if self._rec is not None:
            self._rec.set_time("mission", duration=t)
            self._rec.log(path, getattr(self.rr, archetype_factory)(*args, **kw))

    def static(self, path: str, archetype_factory: Any, *args: Any, **kw: Any) -> None:
        """Like :meth:`log`, but on no timeline: what holds for the whole run."""
        if self._rec is not None:
            self._rec.log(path, getattr(self.rr, archetype_factory)(*args, **kw), static=True)

    def scalar(self, t: float, path: str, value: float) -> None:
        self.log(t, path, "Scalars", value)

    def text(self, t: float, path: str, text: str) -> None:
        self.log(t, path, "TextLog", text)

    def series(self, t: float, path: str, value: float) -> None:
        self._buffer("scalar", t, path, value)

    def level(self, t: float, path: str, value: float) -> None:
        """``path`` is ``value`` from ``t`` on: nothing when unchanged, else the old value and
        the new one, both at ``t``."""
        old = self._levels.get(path)
        if self._rec is None or old == value:
            return
        self._levels[path] = value
        if old is not None:
            self._buffer("scalar", t, path, old)
        self._buffer("scalar", t, path, value)

    def point(self, t: float, path: str, xyz: Vec3) -> None:
        self._buffer("point", t, path, xyz)

    def arrow(self, t: float, path: str, origin: Vec3, vector: Vec3) -> None:
        self._buffer("arrow", t, path, (origin, vector))

    def strip(self, t: float, path: str, points: list[Vec3]) -> None:
        self._buffer("strip", t, path, points)

    def note(self, t: float, path: str, text: str) -> None:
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

    def send_due(self, t: float, at_most: int | None = None) -> None:
        """Send the buffered streams due at mission time ``t`` (when nothing waits): every one,
        or the ``at_most`` oldest (one send costs a few hundred µs: a loop that must answer
        soon spreads them over its turns)."""
        due = [
            (times[0], path)
            for path, (_, times, _) in self._streams.items()
            if times and (len(times) >= SERIES_BATCH or t - times[0] >= SERIES_MAX_AGE_S)
        ]
        if at_most is not None and len(due) > at_most:
            due = sorted(due)[:at_most]
        for _, path in due:
            self._send(path)

    def _send(self, path: str) -> None:
        kind, times, values = self._streams[path]
        index = self.rr.TimeColumn("mission", duration=times)
        self._rec.send_columns(path, indexes=[index], columns=_COLUMNS[kind](self.rr, values))
        times.clear()
        values.clear()

    def close(self) -> None:
        """Send every buffered stream and flush the file."""
        if self._rec is not None:
            self.send_due(math.inf)
            self._rec.flush()
            self._rec = None


# ---------------------------------------------------------------- what each process logs
def record_access(
    rec: Recording, i: int, t: float, omega: float, beta_hat: float | None, tau_next: float
) -> None:
    """Agent ``i``'s access at ``t`` [s]: ω (8a), β̂ (12) (None: no neighbour row), τ_next."""
    if not rec.enabled:
        return
    if beta_hat is not None:
        rec.series(t, f"beta_hat/{i}", beta_hat)
    rec.series(t, f"omega/{i}", omega)
    rec.series(t, f"tau_next/{i}", tau_next)
    rec.series(t, f"interval/{i}", tau_next - t)
    rec.note(t, f"events/agent-{i}", f"access: omega={omega:.4f} tau_next={tau_next:.3f}")


def record_measurement(
    rec: Recording,
    i: int,
    t: float,
    pose: Vec3,
    phi: tuple[float, float],
    x_hat: tuple[float, float],
    d_star: float,
    z_x: float,
) -> None:
    """Agent ``i``'s bearing ``phi`` taken at ``t`` [s] at ``pose`` [m] and its x̂ (9a) [m],
    drawn at altitude ``z_x`` [m] with its D* circle."""
    if not rec.enabled:
        return
    base = f"agents/{i}"
    x3 = (x_hat[0], x_hat[1], z_x)
    rec.point(t, f"{base}/x_hat", x3)
    rec.strip(t, f"{base}/sight", [x3, pose])
    rec.arrow(t, f"{base}/bearing", pose, (phi[0], phi[1], 0.0))
    rec.strip(t, f"{base}/circle", circle(x_hat, d_star, z_x))
    rec.note(t, f"events/agent-{i}", f"measurement: x_hat=({x_hat[0]:.3f}, {x_hat[1]:.3f})")


def record_vehicle(
    rec: Recording, t: float, i: int, armed: bool, mode: str, link_ok: bool, stream: str, link: str
) -> None:
    """What vehicle ``i``'s radio knows of it from ``t`` [s] on (called when it changes):
    levels, and a line of text (``link``: the OFFBOARD start-up's state)."""
    if not rec.enabled:
        return
    base = f"vehicles/{i}"
    rec.level(t, f"{base}/armed", float(armed))
    rec.level(t, f"{base}/offboard", float(mode == "OFFBOARD"))
    rec.level(t, f"{base}/link_ok", float(link_ok))
    rec.level(t, f"{base}/stream", STREAM_LEVELS[stream])
    text = f"armed={armed} mode={mode} link_ok={link_ok} stream={stream} startup={link}"
    rec.note(t, f"{base}/status", text)


def record_ring(
    rec: Recording, t: float, version: int, members: list[int], gone: list[int], back: list[int]
) -> None:
    """The cloud's ring from ``t`` [s]: its version, its size, who left and who came back."""
    if not rec.enabled:
        return
    rec.level(t, "cloud/ring/version", float(version))
    rec.level(t, "cloud/ring/members", float(len(members)))
    text = f"version {version}: members {members} (left {gone}, let in {back})"
    rec.note(t, "cloud/ring/changes", text)


def record_supervision(
    rec: Recording, deaths: list[dict[str, Any]], restarts: list[dict[str, Any]]
) -> None:
    """The launcher's supervision (``metrics.json``'s ``supervision``): each death (``t``,
    ``role``, ``code``) and restart (``t``, ``role``, ``pid``, ``ready_s``) in time order."""
    events = [(d["t"], 0, d) for d in deaths] + [(r["t"], 1, r) for r in restarts]
    counts = [0, 0]
    for t, kind, e in sorted(events, key=lambda ev: (ev[0], ev[1])):
        counts[kind] += 1
        if kind == 0:
            text = f"{e['role']} died with exit code {e['code']}"
        else:
            text = f"{e['role']} restarted (pid {e['pid']}), ready in {e['ready_s']} s"
        rec.note(t, "launcher/supervision", text)
        rec.level(t, ("launcher/deaths", "launcher/restarts")[kind], float(counts[kind]))

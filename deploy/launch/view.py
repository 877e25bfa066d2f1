"""``circumnav view RUN``: a run's rerun recording, in the viewer or as a listing.

``RUN/recording.rrd`` merges the processes' ``RUN/rrd/*.rrd`` (:func:`merge_parts`, at the end
of ``circumnav up``; here first if a killed launcher left only the parts).  With a display the
rerun-sdk wheel's ``rerun`` viewer opens it; with ``--print``, or without one, :func:`summarize`
lists each entity path (:mod:`deploy.base.recording`), its archetypes, rows and time span.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from deploy.base.recording import Recording, record_supervision

MERGED = "recording.rrd"
MERGE_TIMEOUT_S = 60.0
_NOT_ARCHETYPES = ("rerun.controls.RowId",)


class ViewError(Exception):
    """A run folder without a recording to show, or no rerun executable: one line."""


def rerun_exe() -> str | None:
    """The ``rerun`` executable of the rerun-sdk wheel (on PATH or beside this Python)."""
    exe = shutil.which("rerun") or str(Path(sys.executable).with_name("rerun"))
    return exe if Path(exe).exists() else None


def parts(run_dir: Path) -> list[Path]:
    """The processes' recordings of a run that are not empty, sorted."""
    return sorted(p for p in (run_dir / "rrd").glob("*.rrd") if p.stat().st_size > 0)


def write_supervision(
    run_dir: Path, recording_id: str, deaths: list[dict[str, Any]], restarts: list[dict[str, Any]]
) -> None:
    """The launcher's part, ``rrd/launcher.rrd``: its supervision's deaths and restarts (none
    written when there were none)."""
    if not deaths and not restarts:
        return
    rec = Recording(run_dir, "launcher", recording_id)
    record_supervision(rec, deaths, restarts)
    rec.close()


def merge_parts(run_dir: Path) -> Path | None:
    """``run_dir/recording.rrd`` merged from ``rrd/*.rrd`` (None: no part, or no rerun)."""
    found, exe = parts(run_dir), rerun_exe()
    if not found or exe is None:
        return None
    out = run_dir / MERGED
    cmd = [exe, "rrd", "merge", *map(str, found)]
    with out.open("wb") as f:
        subprocess.run(cmd, stdout=f, stderr=subprocess.DEVNULL, timeout=MERGE_TIMEOUT_S)
    return out if out.stat().st_size > 0 else None


def find_recording(run: Path) -> Path:
    """The merged recording of run folder ``run``, merged now if only its parts are there."""
    if not run.is_dir():
        raise ViewError(f"{run}: no such run folder (expected the folder `circumnav up` wrote)")
    merged = run / MERGED
    if merged.is_file() and merged.stat().st_size > 0:
        return merged
    if not parts(run):
        raise ViewError(
            f"{run}: no recording in this run folder (no {MERGED}, no rrd/*.rrd; "
            "was it run with --no-recording?)"
        )
    if rerun_exe() is None:
        raise ViewError(f"{run}: no {MERGED} and no `rerun` executable to merge rrd/*.rrd")
    if (got := merge_parts(run)) is None:
        raise ViewError(f"{run}: `rerun rrd merge` of rrd/*.rrd wrote nothing")
    return got


@dataclass(slots=True)
class Entity:
    """What one entity path of a recording holds: archetypes, rows, mission-time span [s]."""

    path: str
    archetypes: set[str] = field(default_factory=set)
    rows: int = 0
    static: bool = False
    t_min: float = float("inf")
    t_max: float = float("-inf")


def summarize(rrd: Path) -> dict[str, Entity]:
    """Every entity path of ``rrd`` (rerun's own properties left out), by path."""
    import pyarrow as pa
    import pyarrow.compute as pc
    from rerun.chunk import RrdReader

    out: dict[str, Entity] = {}
    for chunk in RrdReader(rrd).stream():
        path = chunk.entity_path
        if path.startswith("/__"):
            continue
        e = out.setdefault(path, Entity(path))
        e.rows += chunk.num_rows
        e.static = e.static or chunk.is_static
        batch = chunk.to_record_batch()
        for name in batch.schema.names:
            if ":" in name and name not in _NOT_ARCHETYPES:
                e.archetypes.add(name.split(":")[0])
        if "mission" in chunk.timeline_names:
            span = pc.min_max(batch.column("mission").cast(pa.int64()))  # [ns]
            if span["min"].is_valid:
                e.t_min = min(e.t_min, span["min"].as_py() / 1e9)
                e.t_max = max(e.t_max, span["max"].as_py() / 1e9)
    return dict(sorted(out.items()))


def format_summary(rrd: Path, entities: Mapping[str, Entity]) -> str:
    """A table of :func:`summarize`'s entities under one line on the whole recording."""
    rows = sum(e.rows for e in entities.values())
    lines = [f"{rrd}: {len(entities)} entity paths, {rows} rows (timeline: mission [s])"]
    width = max((len(p) for p in entities), default=6)
    lines.append(f"{'entity':<{width}}  {'kind':<22} {'rows':>7}  mission time [s]")
    for e in entities.values():
        span = "static" if e.static and e.t_min > e.t_max else f"{e.t_min:.2f} .. {e.t_max:.2f}"
        kinds = ", ".join(sorted(e.archetypes))
        lines.append(f"{e.path:<{width}}  {kinds:<22} {e.rows:>7}  {span}")
    return "\n".join(lines)


def view(run: Path, print_only: bool = False, env: Mapping[str, str] | None = None) -> int:
    """The body of ``circumnav view``: the viewer on ``run``'s recording, or its listing
    (``print_only``, or no display); exit status 1 with one line when there is none."""
    env = os.environ if env is None else env
    try:
        rrd = find_recording(run)
    except ViewError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    if print_only or not (env.get("DISPLAY") or env.get("WAYLAND_DISPLAY")):
        if not print_only:
            print("no display (DISPLAY, WAYLAND_DISPLAY): listing the recording instead")
        print(format_summary(rrd, summarize(rrd)))
        return 0
    if (exe := rerun_exe()) is None:
        print("error: no `rerun` executable (pip install rerun-sdk)", file=sys.stderr)
        return 1
    return subprocess.run([exe, str(rrd)], check=False, env=dict(env)).returncode

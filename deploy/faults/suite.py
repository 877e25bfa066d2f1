"""The suite: run the scenarios, write the table (``circumnav faults``)."""

from __future__ import annotations

import json
import math
import os
import sys
from collections.abc import Callable, Sequence
from dataclasses import asdict
from pathlib import Path
from typing import Any

from deploy.faults import cloud_agents, configs, membership, pauses, rogue, supervised, vehicles
from deploy.faults.analysis import format_table
from deploy.faults.rerun import Scenario
from deploy.faults.results import FaultResult
from deploy.faults.runner import RunRecord
from deploy.faults.settings import SEED

SCENARIOS: dict[str, tuple[Scenario, str | None]] = {
    # name: (function, the baseline it compares with: flown "virtual"ly, as "processes", none)
    "cloud_loss": (cloud_agents.cloud_loss, "virtual"),
    "cloud_burst": (cloud_agents.cloud_burst, "virtual"),
    "cloud_kill": (cloud_agents.cloud_kill, "processes"),
    "agent_restart": (cloud_agents.agent_restart, "processes"),
    "agent_partition": (cloud_agents.agent_partition, "virtual"),
    "agent_netns": (cloud_agents.agent_netns, "processes"),
    "supervised_world": (supervised.supervised_world, "processes"),
    "agent_leave": (membership.agent_leave, "processes"),
    "radio_loss": (vehicles.radio_loss, "virtual"),
    "radio_cut": (vehicles.radio_cut, "processes"),
    "mocap": (vehicles.mocap, "virtual"),
    "clock_offset": (vehicles.clock_offset, "virtual"),
    "bad_config": (configs.bad_config, None),
    "missing_vehicle": (configs.missing_vehicle, None),
    "rogue_client": (rogue.rogue_client, "processes"),
}

BASELINES: dict[str, Callable[[int, Path], RunRecord]] = {
    "virtual": cloud_agents.run_virtual_baseline,
    "processes": cloud_agents.run_baseline,
}


def run_suite(out: Path, seed: int = SEED, only: Sequence[str] = ()) -> list[FaultResult]:
    """Run the scenarios (``only``: a subset, by name) after the baseline runs they need
    (virtual, processes), printing each row's outcome; returns the rows, the baselines' first."""
    names = list(only) or list(SCENARIOS)
    rows: list[FaultResult] = []
    bases: dict[str, RunRecord] = {}
    for way, fly in BASELINES.items():
        if any(SCENARIOS[x][1] == way for x in names):
            bases[way] = fly(seed, out)
            rows.append(cloud_agents.baseline_row(bases[way]))
            print(f"baseline ({way}): {rows[-1].outcome} ({bases[way].wall_s:.0f} s)", flush=True)
    for name in names:
        fn, kind = SCENARIOS[name]
        row = fn(seed, out, bases[kind] if kind else None)  # type: ignore[arg-type]
        rows.append(row)
        print(f"{name} ({row.run}): {row.outcome} ({row.wall_s:.0f} s)", flush=True)
        for c in row.failed():
            print(f"  FAILED {c.name}: {c.detail}", flush=True)
    return rows


BEGIN, END = "<!-- faults-table:begin -->", "<!-- faults-table:end -->"


def table_block(rows: Sequence[FaultResult], command: str) -> str:
    wall = sum(r.wall_s for r in rows)
    return (
        f"{BEGIN}\nProduced by `{command}` ("
        f"{wall:.0f} s wall clock):\n\n{format_table(rows)}\n{END}"
    )


def write_doc(path: Path, block: str) -> None:
    """Replace the table between the markers of ``path`` (append it if there are none)."""
    text = path.read_text() if path.exists() else ""
    if BEGIN in text and END in text:
        head, rest = text.split(BEGIN, 1)
        text = head + block + rest.split(END, 1)[1]
    else:
        text = text + ("\n" if text else "") + block + "\n"
    path.write_text(text)


def main(
    out: Path,
    seed: int = SEED,
    only: Sequence[str] = (),
    doc: Path | None = None,
    pause: str | None = None,
) -> int:
    """``circumnav faults``: run, print the table, write ``out/faults.md``, ``out/faults.json``
    (and the table into ``doc``); exit 1 if a scenario failed, 2 for a bad name or ``pause``."""
    for x in only:
        if x not in SCENARIOS:
            print(f"error: --only {x}: expected one of {', '.join(SCENARIOS)}", file=sys.stderr)
            return 2
    before = os.environ.get(pauses.ENV)
    if pause is not None:
        try:
            pauses.PauseModel.parse(pause)
        except ValueError as exc:
            print(f"error: --pauses {exc}", file=sys.stderr)
            return 2
        os.environ[pauses.ENV] = pause  # every run of the suite reads it
    try:
        out.mkdir(parents=True, exist_ok=True)
        rows = run_suite(out, seed, only)
    finally:  # the caller's environment as it was
        if before is None:
            os.environ.pop(pauses.ENV, None)
        else:
            os.environ[pauses.ENV] = before
    command = (
        "circumnav faults"
        + "".join(f" --only {x}" for x in only)
        + (f" --seed {seed}" if seed != SEED else "")
        + (f" --pauses {pause}" if pause else "")
    )
    block = table_block(rows, command)
    print("\n" + format_table(rows))
    (out / "faults.md").write_text(block + "\n")
    (out / "faults.json").write_text(json.dumps([_row_json(r) for r in rows], indent=1))
    if doc is not None:
        write_doc(doc, block)
    return 1 if any(r.outcome == "fail" for r in rows) else 0


def _row_json(r: FaultResult) -> dict[str, Any]:
    keys = "fault run parameters outcome recovery_s extra_accesses data_lost notes wall_s run_dir"
    out = {k: getattr(r, k) for k in keys.split()}
    out.update(recovery_s=r.recovery_s if math.isfinite(r.recovery_s) else None)
    out.update(wall_s=round(r.wall_s, 1), checks=[asdict(c) for c in r.checks])
    return out

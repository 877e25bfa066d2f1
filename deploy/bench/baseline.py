"""``circumnav bench baseline``: this checkout's fleet against another checkout's, side by side.

Per fleet size, the same loopback fleet flies from this checkout ("now") and from ``checkout``
("baseline", e.g. ``git worktree add ../main-before REV``), alternated in rounds so that each
pair shares the machine's state.  Each flight runs in a child interpreter on that checkout's
own ``fleet_run`` (``deploy.bench.runtime``, or ``deploy.bench_runtime`` in older layouts) and
default config: pose -> setpoint p50 / p99 and the cores the fleet used.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

from deploy.bench.common import medians, ms

CHILD = """
import json, sys
from pathlib import Path
if Path("deploy/bench/runtime.py").exists():  # this checkout's layout, not an installed one's
    from deploy.bench.runtime import fleet_run
else:
    from deploy.bench_runtime import fleet_run
n, duration, out = int(sys.argv[1]), float(sys.argv[2]), Path(sys.argv[3])
result = fleet_run(n, duration, out, json.loads(sys.argv[4]))
(out / "result.json").write_text(json.dumps(result, default=str))
"""


def flight(
    checkout: Path, n: int, duration: float, out: Path, extra: dict[str, str]
) -> dict[str, Any]:
    """One fleet of ``n`` flown for ``duration`` s by ``checkout``'s own code, with the config
    overrides ``extra``; its figures."""
    out.mkdir(parents=True, exist_ok=True)
    env = {**os.environ, "PYTHONPATH": str(checkout)}
    argv = [sys.executable, "-c", CHILD, str(n), str(duration), str(out), json.dumps(extra)]
    done = subprocess.run(
        argv, cwd=checkout, env=env, capture_output=True, text=True, timeout=duration + 300
    )
    if done.returncode != 0:
        raise RuntimeError(f"{checkout}: fleet of {n} failed:\n{done.stderr[-2000:]}")
    r = json.loads((out / "result.json").read_text())
    lat = r.get("pose_to_setpoint") or {}
    return {
        "p50_ms": ms(lat, "run_p50_s"),
        "p99_ms": ms(lat, "run_p99_s"),
        "samples": lat.get("count"),
        "cores": r.get("flight_cores", {}).get("all"),
    }


def compare(
    sides: dict[str, Path],
    sizes: list[int],
    duration: float,
    pairs: int,
    work: Path,
    pose_hz: float = 0.0,
) -> dict[str, Any]:
    """Every size flown by every side ``pairs`` times, the sides alternated in each round."""
    out: dict[str, Any] = {
        "duration_s": duration,
        "agent_pose_hz": pose_hz,
        "pairs": pairs,
        "sides": {k: str(v) for k, v in sides.items()},
        "sizes": {},
    }
    # agents taking pose_hz poses a second (0: every mocap frame), their commands' timer below it
    thin = {"rates.agent_pose_hz": f"{pose_hz:g}", "rates.control_hz": f"{0.8 * pose_hz:g}"}
    extra = thin if pose_hz else {}
    for n in sizes:
        runs: dict[str, list[dict[str, Any]]] = {side: [] for side in sides}
        for k in range(pairs):
            for side, checkout in sides.items():
                r = flight(checkout, n, duration, work / f"n{n}" / f"{side}{k}", extra)
                runs[side].append(r)
                print(
                    f"N = {n:3d} {side:9s} round {k + 1}: p50 {r['p50_ms']:.2f} ms, "
                    f"p99 {r['p99_ms']:.2f} ms, cores {r['cores']:.2f}",
                    flush=True,
                )
        summary = {side: medians(rs) for side, rs in runs.items()}
        out["sizes"][str(n)] = {"runs": runs, "median": summary}
    return out


def print_table(result: dict[str, Any]) -> None:
    sides = list(result["sides"])
    first = sides[0]
    print(f"\n{'N':>4} {'side':10s} {'p50 ms':>8} {'p99 ms':>8} {'cores':>6} {'p99/' + first:>10}")
    for n, entry in result["sizes"].items():
        base = entry["median"][first]["p99_ms"]
        for side in sides:
            m = entry["median"][side]
            ratio = m["p99_ms"] / base if m["p99_ms"] and base else float("nan")
            print(
                f"{n:>4} {side:10s} {m['p50_ms']:8.2f} {m['p99_ms']:8.2f} {m['cores']:6.2f} "
                f"{ratio:10.2f}"
            )


def main(
    checkout: Path, sizes: list[int], duration: float, pairs: int, out: Path, pose_hz: float = 0.0
) -> int:
    here = Path(__file__).resolve().parents[2]
    if not (checkout / "deploy").is_dir():
        print(
            f"checkout = {checkout}: expected a circumnav checkout (a folder with deploy/)",
            file=sys.stderr,
        )
        return 2
    sides = {"baseline": checkout.resolve(), "now": here}
    with tempfile.TemporaryDirectory(prefix="bench-baseline-") as tmp:
        result = compare(sides, sizes, duration, pairs, Path(tmp), pose_hz)
    print_table(result)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=2))
    print(f"\nwrote {out}")
    return 0

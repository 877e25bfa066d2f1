"""``circumnav bench fastpath``: the fleet on the fast path and on Zenoh, side by side.

For each fleet size, the same fleet (:func:`deploy.bench.runtime.fleet_run`: loopback, the
bench's gains and start) flies twice in a row, first with ``fastpath.enabled`` (poses and
commands as UDP datagrams, :mod:`deploy.base.fastpath`), then on Zenoh, optionally with the agents
taking fewer poses (``--pose-hz``).  Prints pose -> setpoint p50 / p99, the setpoints sent,
the cores in flight and the share of the CPUs the hypervisor took meanwhile, and writes JSON.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path
from typing import Any

from deploy.bench.runtime import _latency_ms, fleet_run
from deploy.faults.runner import steal_s, stolen_pct


def compare(sizes: list[int], duration: float, pose_hz: float = 0.0) -> list[dict[str, Any]]:
    """Each size on the fast path, then on Zenoh; the records of :func:`fleet_run` with the
    hypervisor's share of the CPUs [%] over each flight (``steal_pct``)."""
    thin = {} if pose_hz == 0 else {"rates.agent_pose_hz": f"{pose_hz:g}",
                                    "rates.control_hz": f"{0.8 * pose_hz:g}"}
    out = []
    with tempfile.TemporaryDirectory() as tmp:
        for n in sizes:
            for fast in (True, False):
                extra = {**thin, "fastpath.enabled": "true" if fast else "false"}
                t0, s0 = time.monotonic(), steal_s()
                r = fleet_run(n, duration, Path(tmp) / f"{n}-{fast}", extra)
                s1, wall = steal_s(), time.monotonic() - t0
                r["fastpath"], r["agent_pose_hz"] = fast, pose_hz
                r["steal_pct"] = stolen_pct(s0, s1, wall)
                out.append(r)
                steal = "?" if r["steal_pct"] is None else f"{r['steal_pct']:.1f} %"
                print(f"N={n} {'fast path' if fast else 'Zenoh    '}: pose->setpoint "
                      f"{_latency_ms(r['pose_to_setpoint'])}; cores "
                      f"{r['flight_cores'].get('all', float('nan')):.2f} (agents "
                      f"{r['flight_cores'].get('agents_total', float('nan')):.2f}); the "
                      f"hypervisor took {steal}", flush=True)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="circumnav bench fastpath", description=__doc__)
    ap.add_argument("--sizes", default="5,20,50", help="fleet sizes (default: 5,20,50)")
    ap.add_argument("--duration", type=float, default=20.0, help="seconds of flight (20)")
    ap.add_argument("--pose-hz", type=float, default=0.0,
                    help="rates.agent_pose_hz of both (default: 0, every mocap frame)")
    ap.add_argument("--out", default="out/bench_fastpath.json", help="JSON output file")
    args = ap.parse_args(argv)
    sizes = [int(x) for x in args.sizes.split(",") if x]
    res = compare(sizes, args.duration, args.pose_hz)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(res, indent=1, default=str))
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""What the world process reports: its ``wire.Metrics`` values (``world/main`` and one
``world/vehicle-<i>`` per vehicle) and the final ``<run-dir>/metrics/world.json``."""

from __future__ import annotations

import time
from collections import Counter
from collections.abc import Mapping
from pathlib import Path
from typing import Any, Final

from deploy.base import realtime, wire
from deploy.base.linkmodel import summed
from deploy.base.session import write_json

VEHICLE_TOTALS: Final = (
    "rx_packets",
    "bad_data",
    "rx_errors",
    "setpoints",
    "setpoints_rejected",
    "commands",
    "commands_denied",
    "telemetry_sent",
    "tx_errors",
    "watchdog_holds",
    "watchdog_lands",
)
"""The vehicles' counters whose totals ``world/main`` carries (``veh.<name>``)."""
MOCAP_COUNTS: Final = ("captured", "dropped", "published", "thinned")
ROLE: Final = "world"
NAME: Final = "main"


def main_values(w: Any, now: float) -> dict[str, wire.MetricValue]:
    """The ``world/main`` metrics (at most ``wire.METRICS_MAX`` entries); ``now`` [s,
    monotonic] closes the loop's statistics window."""
    values: dict[str, wire.MetricValue] = {"t": round(w.t_state, 6)}
    values.update(w.stats.snapshot(now, time.process_time()))
    values["vehicles.emulated"] = len(w.emulated)
    values["vehicles.real"] = len(w.real)
    totals = Counter[str]()
    for em in w.emulated:
        totals.update(em.vehicle.counters())
    values.update({f"veh.{name}": totals[name] for name in VEHICLE_TOTALS})
    values["mocap.frames"] = w.frames
    for name in MOCAP_COUNTS:
        values[f"mocap.{name}"] = sum(getattr(em, name) for em in w.emulated)
    values["mocap.queued"] = sum(len(em.line) for em in w.emulated)
    for name in ("queries", "rejected", "failed_replies"):
        values[f"bearing.{name}"] = w.counts[f"bearing.{name}"]
    channels = w.bearing.values()
    values["bearing.replies"] = sum(ch.replies for ch in channels)
    values["bearing.lost"] = sum(ch.lost for ch in channels)
    values["bearing.queued"] = sum(len(ch.line) for ch in channels)
    values["bearing.last_reject"] = w.last_reject
    for name in ("real.poses", "real.poses_rejected"):
        values[name] = w.counts[name]
    values["inbox.dropped"] = w.inbox.dropped
    links = {"mocap": [em.line for em in w.emulated], "bearing": [ch.line for ch in channels]}
    for link, lines in links.items():
        total = summed(line.model.counters for line in lines).as_dict()
        total["total_delay_s"] = round(float(total["total_delay_s"]), 6)
        values.update(_prefixed(f"link.{link}", total))
    return values


def vehicle_values(w: Any, agent: int) -> dict[str, wire.MetricValue]:
    """The ``world/vehicle-<agent>`` metrics."""
    values: dict[str, wire.MetricValue] = {"real": agent in w.real}
    em = w.by_agent.get(agent)
    if em is not None:
        values.update(em.vehicle.counters())
        x, y, z = em.vehicle.state.position
        machine = em.vehicle.offboard
        values.update(x=float(x), y=float(y), z=float(z), armed=machine.armed)
        values["phase"] = machine.phase.value
        values.update({f"mocap.{name}": getattr(em, name) for name in MOCAP_COUNTS})
        values.update(_prefixed("link.mocap", em.line.model.counters.as_dict()))
    ch = w.bearing[agent]
    values.update({"bearing.replies": ch.replies, "bearing.lost": ch.lost})
    values.update(_prefixed("link.bearing", ch.line.model.counters.as_dict()))
    return values


def _prefixed(prefix: str, values: Mapping[str, Any]) -> dict[str, Any]:
    return {f"{prefix}.{name}": value for name, value in values.items()}


def final_metrics(w: Any) -> dict[str, Any]:
    """Everything, for ``<run-dir>/metrics/world.json``."""
    return {
        "role": ROLE,
        "name": NAME,
        "t_wall": time.time(),
        "main": main_values(w, time.monotonic()),
        "sched": realtime.policy(),
        "window_last_published": w.last_metrics,
        "bearing_rejected": dict(w.rejected),
        "vehicles": {str(i): vehicle_values(w, i) for i in range(1, w.n + 1)},
    }


def write_metrics(run_dir: Path, data: Mapping[str, Any]) -> None:
    """``data`` to ``<run_dir>/metrics/world.json`` (written whole, then renamed)."""
    out = run_dir / "metrics"
    out.mkdir(parents=True, exist_ok=True)
    write_json(out / "world.json", data, indent=1, sort_keys=True)

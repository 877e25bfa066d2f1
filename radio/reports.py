"""What a radio bridge reports: each vehicle's ``wire.VehicleStatus``, its ``wire.Metrics``
values and the final ``<run-dir>/metrics/radio-<name>.json``.  Each function reads the
``radio.bridge.Bridge`` it is given (typed ``Any``: this module is below the bridge)."""

from __future__ import annotations

import dataclasses
from typing import Any, Final

from deploy.base import realtime, wire
from deploy.base.linkmodel import summed
from deploy.base.session import write_json
from radio.served_vehicle import Vehicle
from radio.startup import LinkState
from radio.watchdog import Stream, WatchdogCounts, px4_mode_name

LINK_OK_S: Final = 1.5
"""A link is OK while the vehicle was heard (heartbeat or telemetry) this recently [s]."""
_LINK_STATS: Final = (
    "setpoints_sent",
    "commands_sent",
    "command_retries",
    "datagrams_received",
    "heartbeats_received",
    "acks_received",
    "telemetry_received",
    "bad_data",
    "send_errors",
    "recv_errors",
)


def link_ok(v: Vehicle, now: float) -> bool:
    """The vehicle was heard within :data:`LINK_OK_S` of ``now`` [s]."""
    return v.heard_at is not None and now - v.heard_at < LINK_OK_S


def vehicle_status(v: Vehicle, now: float) -> wire.VehicleStatus:
    """What the agents are told about vehicle ``v`` at ``now`` [s, mission time]."""
    setpoints, acks, heartbeats = v.link.status_counts()
    return wire.VehicleStatus(
        agent=v.agent,
        t=now,
        armed=bool(v.link.armed),
        mode=px4_mode_name(v.link.heartbeat),
        link_ok=link_ok(v, now),
        setpoints_sent=setpoints,
        acks=acks,
        heartbeats=heartbeats,
        stream=v.watchdog.state.value,
        stream_since=v.watchdog.since,
    )


def _lines(v: Vehicle) -> dict[str, Any]:
    """Vehicle ``v``'s modelled links (None: a perfect one), by name."""
    return {
        "command": v.commands,
        "mavlink_out": v.transport.out_line,
        "mavlink_in": v.transport.in_line,
    }


def _vehicle_totals(vehicles: list[Vehicle], now: float) -> dict[str, wire.MetricValue]:
    out: dict[str, wire.MetricValue] = {"vehicles": len(vehicles)}
    for state in LinkState:
        out[f"link.{state.value}"] = sum(v.link.state is state for v in vehicles)
    out["link_ok"] = sum(link_ok(v, now) for v in vehicles)
    for stream in Stream:
        out[f"stream.{stream.value}"] = sum(v.watchdog.state is stream for v in vehicles)
    for f in dataclasses.fields(WatchdogCounts):
        out[f"commands.{f.name}"] = sum(getattr(v.watchdog.counts, f.name) for v in vehicles)
    return out


def _link_totals(vehicles: list[Vehicle], now: float) -> dict[str, wire.MetricValue]:
    out: dict[str, wire.MetricValue] = {}
    stats = [v.link.stats(now) for v in vehicles]
    for name in _LINK_STATS:
        out[f"mavlink.{name}"] = sum(int(s[name]) for s in stats)
    out["mavlink.no_peer"] = sum(v.transport.no_peer for v in vehicles)
    out["mavlink.delayed_send_errors"] = sum(v.transport.send_errors for v in vehicles)
    for name in ("command", "mavlink_out", "mavlink_in"):
        lines = [_lines(v)[name] for v in vehicles]
        c = summed(line.model.counters for line in lines if line is not None)
        out[f"linkmodel.{name}.sent"] = c.sent
        out[f"linkmodel.{name}.delivered"] = c.delivered
        out[f"linkmodel.{name}.dropped"] = c.dropped
    return out


def _latency_values(b: Any) -> dict[str, wire.MetricValue]:
    out: dict[str, wire.MetricValue] = {}
    for key, value in b.latency.summary().items():
        if value is not None:
            name = key.replace("_s", "_ms")
            out[f"latency.{name}"] = value if key == "count" else round(value * 1e3, 3)
    early = b.latency_before_start
    if early.count:
        out["latency_before_start.count"] = early.count
        out["latency_before_start.max_ms"] = round(1e3 * (early.max or 0.0), 3)
    wait = b.inbox_wait
    if wait.count:
        out["inbox_wait.p99_ms"] = round(1e3 * (wait.percentile(99.0) or 0.0), 3)
        out["inbox_wait.max_ms"] = round(1e3 * (wait.max or 0.0), 3)
    return out


def metrics(b: Any) -> dict[str, wire.MetricValue]:
    """Aggregate counters over the bridge's vehicles (<= 64 values, wire.Metrics' cap)."""
    now = b.clock()
    vehicles = b.vehicles
    out = _vehicle_totals(vehicles, now)
    out.update({f"commands.{k}": n for k, n in b.counts.items() if k != "loop_iterations"})
    out["commands.inbox_dropped"] = b.inbox.dropped
    out["startup_failures"] = sum(v.startup_failures for v in vehicles)
    out["engages"] = sum(v.engages for v in vehicles)
    out["engage_failures"] = sum(v.engage_failures for v in vehicles)
    out.update(_link_totals(vehicles, now))
    out.update(_latency_values(b))
    out["loop_iterations"] = b.counts["loop_iterations"]
    out["cpu_percent"] = round(b.cpu_percent_now(), 1)
    return out


def _vehicle_report(v: Vehicle, now: float) -> dict[str, Any]:
    return {
        "link": v.link.stats(now),
        "stream": v.watchdog.state.value,
        "watchdog": dataclasses.asdict(v.watchdog.counts),
        "startup_failures": v.startup_failures,
        "last_failure": v.failure,
        "engages": v.engages,
        "engage_failures": v.engage_failures,
        "latency": v.latency.summary(),
        "latency_before_start": v.latency_before_start.summary(),
        "linkmodel": {
            name: line.model.counters.as_dict()
            for name, line in _lines(v).items()
            if line is not None
        },
        "status": dataclasses.asdict(vehicle_status(v, now)),
    }


def write_final(b: Any) -> None:
    """Aggregates plus per-vehicle detail to ``<run_dir>/metrics/radio-<name>.json`` (written
    whole, then renamed)."""
    now = b.clock()
    report = {
        "role": b.ROLE,
        "name": b.s.name,
        "t": now,
        "values": metrics(b),
        "latency": b.latency.summary(),
        "latency_before_start": b.latency_before_start.summary(),
        "inbox_wait": b.inbox_wait.summary(),
        "sched": realtime.policy(),
        "clock": {
            "steps": b.fleet_clock.steps,
            "step_max_ms": round(1e3 * b.fleet_clock.step_max, 3),
        },
        "vehicles": {str(v.agent): _vehicle_report(v, now) for v in b.vehicles},
    }
    path = b.s.run_dir / "metrics" / f"radio-{b.s.name}.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    write_json(path, report, indent=1, default=str)

"""``circumnav bench vehicles``: how well the fleet holds D* per vehicle model and setpoint mode.

Each row is one loopback fleet of 5 (:class:`deploy.launch.up.Fleet`) flown for ``duration`` s:
a vehicle model (:data:`MODELS`) under each setpoint mode (``radios.mode``), and mixed fleets
whose agent 5 flies a separate ``circumnav vehicle`` with poses from its telemetry.  Per row:
each vehicle's mean distance to the target over the last ``window`` s, the worst error against
D* [%], the observer's convergence times, the agents' lead and command gain (agent/lead.py) and
in gusts the floor (:func:`gust_floor`).  Flights run one after the other (docs/VEHICLES.md).
"""

from __future__ import annotations

import dataclasses
import json
import math
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Protocol

from agent.lead import command_gain, command_lead, steady_rate
from deploy.base.config import DeployConfig, RealVehicle, initial_positions, load_config
from deploy.base.ports import free_udp_block, loopback_overrides
from deploy.base.typed_config import ConfigError, parse_override
from deploy.launch.observer import Observer, angle_errors
from deploy.launch.supervise import Supervisor
from deploy.launch.up import Fleet
from world import vehicle
from world.parts import vehicle_params, vehicle_wind

STEADY_WIND = {"vehicles.wind.speed_m_s": "1.0", "vehicles.wind.direction_deg": "30"}
"""The steady wind: 1 m/s toward 30°."""
WIND = {**STEADY_WIND, "vehicles.wind.gust_std_m_s": "0.3", "vehicles.wind.seed": "7"}
"""The gusty rows: the steady wind plus gusts of 0.3 m/s per axis (τ = 2 s)."""

MODELS: dict[str, dict[str, str]] = {
    "single_integrator": {"vehicles.model": "single_integrator"},
    "second_order": {"vehicles.model": "second_order"},
    "multicopter": {"vehicles.model": "multicopter"},
    "multicopter+steady_wind": {"vehicles.model": "multicopter", **STEADY_WIND},
    "multicopter+wind": {"vehicles.model": "multicopter", **WIND},
}
MODES = ("velocity", "position_velocity")
SERVED = ("multicopter", "multicopter+wind")
"""The mixed fleets: agent 5's vehicle a separate ``circumnav vehicle`` of this model."""


@dataclasses.dataclass(frozen=True, slots=True)
class Row:
    """One flight: a label, its model's overrides, the setpoint mode, a served vehicle?"""

    model: str
    mode: str
    overrides: dict[str, str]
    served: bool = False


def plan(only: Sequence[str] = ()) -> list[Row]:
    """Every (model, mode) row, then the mixed fleet; ``only``: labels to keep (model or
    ``model/mode``, or "served")."""
    rows = [Row(m, mode, o) for m, o in MODELS.items() for mode in MODES]
    rows += [
        Row(f"{m}, agent 5 served (telemetry)", "position_velocity", {**MODELS[m]}, served=True)
        for m in SERVED
    ]
    if not only:
        return rows
    keep = set(only)
    return [
        r
        for r in rows
        if r.model in keep or f"{r.model}/{r.mode}" in keep or (r.served and "served" in keep)
    ]


def config(row: Row) -> DeployConfig:
    """The row's fleet on fresh loopback ports, every radio in the row's mode."""
    sets = {**loopback_overrides(5), **row.overrides}
    if row.served:
        sets["vehicles.pose_source"] = "telemetry"
    cfg = load_config(None, sets)
    radios = tuple(dataclasses.replace(r, mode=row.mode) for r in cfg.radios)  # type: ignore[arg-type]
    cfg = dataclasses.replace(cfg, radios=radios)
    if row.served:
        port = free_udp_block(1, avoid=[cfg.vehicles.port(i) for i in range(1, 6)])
        x, y = initial_positions(cfg)[4]
        start = (float(x), float(y))
        real = RealVehicle(agent=5, uri=f"udpout:127.0.0.1:{port}", start=start)
        cfg = dataclasses.replace(cfg, vehicles=dataclasses.replace(cfg.vehicles, real=(real,)))
    return cfg


@contextmanager
def served_vehicle(cfg: DeployConfig, log_dir: Path) -> Iterator[None]:
    """``circumnav vehicle`` for each of ``cfg.vehicles.real`` (udpin on its port, its model and
    wind, at its start), supervised (logs in ``log_dir``) and stopped on leaving."""
    w = cfg.vehicles.wind
    with Supervisor(log_dir) as sup:
        for r in cfg.vehicles.real:
            _, host, port = r.endpoint
            x, y = r.start or (0.0, 0.0)
            argv = ["deploy.cli", "vehicle", f"--url=udpin:{host}:{port}"]
            argv += [f"--sysid={r.agent}", f"--model={cfg.vehicles.model_of(r.agent)}"]
            argv += ["--streams=onboard", "--start", str(x), str(y), "0"]
            argv += [f"--wind={w.speed_m_s}", f"--wind-dir={w.direction_deg}"]
            argv += [f"--gust={w.gust_std_m_s}", f"--gust-tau={w.gust_tau_s}", f"--seed={w.seed}"]
            sup.start(f"vehicle-{r.agent}", argv)
        yield


def radii(
    poses: dict[int, list[tuple[float, float, float]]], target: tuple[float, float], t_from: float
) -> dict[int, float]:
    """Each vehicle's mean distance [m] to ``target`` over its poses from ``t_from`` [s]."""
    out = {}
    for i, ps in sorted(poses.items()):
        r = [math.hypot(x - target[0], y - target[1]) for t, x, y in ps if t >= t_from]
        out[i] = sum(r) / len(r) if r else math.nan
    return out


def gust_floor(cfg: DeployConfig, duration: float, window: float) -> dict[int, float]:
    """Per vehicle in gusts, what its own loop leaves [m]: its model (world.vehicle at
    ``rates.world_hz``) following a goal on the circle of D* at ω* with the velocity fed
    forward, in its wind (``vehicles.wind``, seeds ``[seed, i]``), its mean radius over the last
    ``window`` of ``duration`` s minus the same without wind (empty without gusts)."""
    out: dict[int, float] = {}
    w, d_star, dt = steady_rate(cfg), cfg.fleet.d_star, 1.0 / cfg.rates.world_hz
    for i in range(1, cfg.fleet.n + 1):
        wind = vehicle_wind(cfg, i)
        if wind is None or wind.params.gust_std == 0.0:
            continue
        params, means = vehicle_params(cfg, i), []
        for gusts in (None, wind):
            state, radii = vehicle.VehicleState((d_star, 0.0, 1.0), (0.0, d_star * w, 0.0)), []
            for k in range(round(duration / dt)):
                c, s = math.cos(w * k * dt), math.sin(w * k * dt)
                on_circle = (d_star * c, d_star * s, 1.0), (-d_star * w * s, d_star * w * c, 0.0)
                goal = vehicle.PositionSetpoint(*on_circle)
                air = gusts.step(dt) if gusts is not None else (0.0, 0.0, 0.0)
                state = vehicle.step(state, goal, dt, params, air)
                if k * dt >= duration - window:
                    radii.append(math.hypot(state.position[0], state.position[1]))
            means.append(sum(radii) / len(radii))
        out[i] = means[1] - means[0]
    return out


class Flight(Protocol):
    """A fleet flown on the virtual clock (``deploy.faults.virtual.VirtualFleet``, handed in by
    the command line: the benches sit below the fault suite)."""

    observer: Observer

    def run(self, until: float) -> None: ...


Virtual = Callable[[DeployConfig], Flight]


def fly(
    row: Row, duration: float, window: float, out: Path, virtual: Virtual | None = None
) -> dict[str, Any]:
    """One row's flight and its figures (``virtual``: flown by it, on the virtual clock)."""
    cfg = config(row)
    run_dir = out / f"{row.model}-{row.mode}".replace("+", "_").replace(" ", "_")[:60]
    run_dir.mkdir(parents=True, exist_ok=True)
    started = time.monotonic()
    if virtual is not None:
        flight = virtual(cfg)
        flight.run(duration)
        obs = flight.observer
    else:
        with served_vehicle(cfg, run_dir / "vehicles"), Fleet(cfg, run_dir, False) as fleet:
            while fleet.mission_time() < duration:
                fleet.pump(0.5)
            fleet.write_results(fleet.stop())
            obs = fleet.observer
    d_star, target = cfg.fleet.d_star, (cfg.target.x, cfg.target.y)
    r = radii(obs.poses, target, duration - window)
    worst = max((abs(v - d_star) for v in r.values()), default=math.nan)
    floor = gust_floor(cfg, duration, window)
    return {
        "model": row.model,
        "mode": row.mode,
        "clock": "wall" if virtual is None else "virtual",
        "overrides": row.overrides,
        "mean_radius_m": {str(i): round(v, 5) for i, v in r.items()},
        "radius_error_pct": 100.0 * worst / d_star,
        "convergence": obs.convergence(),
        **angle_figures(obs, duration - window),
        "ring": obs.ring_order(),  # winding and the closest two vehicles
        "lead_s": {str(i): round(command_lead(cfg, i), 5) for i in range(1, cfg.fleet.n + 1)},
        "gain": {str(i): round(command_gain(cfg, i), 5) for i in range(1, cfg.fleet.n + 1)},
        "gust_floor_m": {str(i): round(v, 5) for i, v in floor.items()},
        "gust_floor_pct": 100.0 * max(map(abs, floor.values())) / d_star if floor else math.nan,
        "wall_s": time.monotonic() - started,
        "run_dir": str(run_dir),
    }


def angle_figures(obs: Observer, t_from: float) -> dict[str, float]:
    """Over the series from ``t_from`` [s]: the worst agent's mean of β_i − 2πm/N in % of 2π/N
    (the angles' bias) and the worst RMS of it [rad] (their spread)."""
    errors = [angle_errors(beta)[1] for t, _, beta in obs.series() if t >= t_from]
    errors = [e for e in errors if len(e) == len(errors[-1])]  # the last ring's
    if not errors:
        return {"angle_error_pct": math.nan, "angle_rms_rad": math.nan}
    per_agent = list(zip(*errors, strict=True))
    slot = 2.0 * math.pi / len(per_agent)
    mean = max(abs(sum(e) / len(e)) for e in per_agent)
    rms = max(math.sqrt(sum(x * x for x in e) / len(e)) for e in per_agent)
    return {"angle_error_pct": 100.0 * mean / slot, "angle_rms_rad": rms}


def print_table(results: list[dict[str, Any]], window: float) -> None:
    head = f"{'model':<44} {'setpoints':<18} {'radius [m] (last ' + str(int(window)) + ' s)':<28}"
    head += f" {'err %':>6} {'ang %':>6} {'t_dist s':>8} {'t_ang s':>8} {'lead s':>7} {'gain':>6}"
    print(head + " floor %  m  closest m")
    for r in results:
        rs = r["mean_radius_m"].values()
        span = f"{min(rs):.4f}-{max(rs):.4f}" if rs else "-"
        c, lead, gain = r["convergence"], max(r["lead_s"].values()), min(r["gain"].values())
        ring = r["ring"]
        print(
            f"{r['model']:<44} {r['mode']:<18} {span:<28} {r['radius_error_pct']:>6.2f} "
            f"{r['angle_error_pct']:>6.2f} "
            f"{c['t_distance_s']:>8.1f} {c['t_angles_s']:>8.1f} {lead:>7.3f} {gain:>6.3f} "
            f"{r['gust_floor_pct']:>7.2f} {ring['winding_final']!s:>2} {ring['closest_m']:>10.3f}"
        )


def main(
    out: Path,
    duration: float,
    window: float,
    only: Sequence[str] = (),
    virtual: Virtual | None = None,
    sets: Sequence[str] = (),
) -> int:
    """Fly every row of :func:`plan` (``virtual``: on the virtual clock, the served rows left
    out; ``sets``: ``KEY=VALUE`` overrides on every row), print the table, write ``out``."""
    if not 0 < window < duration:
        raise SystemExit(f"--window = {window}: expected a number in (0, --duration = {duration})")
    try:
        extra = dict(parse_override(kv) for kv in sets)
    except ConfigError as exc:
        raise SystemExit(f"--set: {exc}") from exc
    rows = [dataclasses.replace(r, overrides={**r.overrides, **extra}) for r in plan(only)]
    rows = [r for r in rows if not (virtual is not None and r.served)]
    if not rows:
        served = "" if virtual is None else " (--virtual flies no served row)"
        labels = [r.model for r in plan()]
        raise SystemExit(f"--only = {list(only)}: expected labels among {labels}{served}")
    results = []
    runs = out.parent / (out.stem + "_runs")
    for row in rows:
        clock = "the wall clock" if virtual is None else "the virtual clock"
        print(f"flying {row.model} / {row.mode} for {duration:g} s on {clock} ...", flush=True)
        results.append(fly(row, duration, window, runs, virtual))
        print_table(results[-1:], window)
    print()
    print_table(results, window)
    out.parent.mkdir(parents=True, exist_ok=True)
    doc = {"duration_s": duration, "window_s": window, "rows": results}
    out.write_text(json.dumps(doc, indent=2, default=str))
    print(f"wrote {out}")
    return 0

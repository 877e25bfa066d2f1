"""Scenarios of the radio link, the motion capture and the clocks."""

from __future__ import annotations

import json
import math
import time
from collections.abc import Mapping
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from agent.core.geometry import TWO_PI
from deploy.faults.analysis import (
    estimate_offset,
    first_below,
    first_still,
    fmt,
    recovery_time,
    window_errors,
)
from deploy.faults.checks import converge_time, data_check, finish, formation_check, process_check
from deploy.faults.rerun import made_again_if_starved
from deploy.faults.results import Check, FaultResult
from deploy.faults.runner import RunRecord, fault_config, run_fleet
from deploy.faults.settings import FAULT_T, LOOSE, NOISY, TAIL_S, TOL, N
from deploy.faults.virtual import run_virtual

RADIO_LOSS = {"links.mavlink.loss_p": "0.3", "links.mavlink.delay_s": "0.1"}
MOCAP_GAPS = [[t, t + 0.4] for t in (4.0, 6.5, 9.0, 11.5)]  # [s]: every pose in them is lost
MOCAP = {  # the overrides of radio_loss and mocap
    "sensors.mocap_noise_std_m": "0.01",
    "sensors.mocap_dropout_p": "0.3",
    "links.mocap.partitions": json.dumps(MOCAP_GAPS),
}


def watchdog_counts(rec: RunRecord) -> dict[int, tuple[Any, ...]]:
    """(holds, lands) of each vehicle's offboard watchdog."""
    counts = rec.processes.get("world", {}).get("vehicles", {})
    keys = ("watchdog_holds", "watchdog_lands")
    return {i: tuple(counts.get(str(i), {}).get(k) for k in keys) for i in range(1, rec.n + 1)}


def radio_loss(seed: int, out: Path, base: RunRecord) -> FaultResult:
    """Radio -> vehicle MAVLink: 30 % of the setpoints lost and 100 ms delay, the whole run
    (the virtual fleet carries no telemetry back: :mod:`deploy.faults.virtual`)."""
    cfg = fault_config(seed, RADIO_LOSS)
    rec = run_virtual("radio_loss", cfg, out)
    holds = watchdog_counts(rec)
    vals = rec.processes.get("radio-radio0", {}).get("values", {})
    sent, dropped = (vals.get(f"linkmodel.mavlink_out.{k}", 0) for k in ("sent", "dropped"))
    t1 = rec.marks["stop"]
    ang = window_errors(rec.series(), t1 - TAIL_S, t1, rec.n, 0.9)
    checks = [
        Check(
            "kept_flying",
            all(la == 0 for _, la in holds.values()),
            f"vehicle watchdog (holds, lands) per vehicle {holds}: no landing",
        ),
        Check("drops_counted", dropped > 0, f"MAVLink link model dropped {dropped} of {sent}"),
        Check(
            "spacing_kept",
            ang is not None and ang[1] < LOOSE * TWO_PI / rec.n,
            f"last {TAIL_S:.0f} s p90 |beta-2pi/N| {fmt(ang[1] if ang else None, '.3f')} rad "
            f"(< {LOOSE:.0%}); p90 |dist-D*| {fmt(ang[0] if ang else None, '.3f')} m",
        ),
    ]
    notes = [
        f"dropped {dropped / max(sent, 1):.0%} of {sent} MAVLink frames",
        f"{sum(h for h, _ in holds.values())} watchdog holds, no landing",
        f"formed ({LOOSE:.0%}) from t = {fmt(converge_time(rec, LOOSE), '.1f')} s",
    ]
    params = "links.mavlink loss_p=0.3, delay 100 ms"
    return finish("radio_loss", params, rec, base, checks, notes, tol=LOOSE)


@made_again_if_starved
def radio_cut(seed: int, out: Path, base: RunRecord) -> FaultResult:
    """Radio <-> vehicle MAVLink cut completely for 3 s (every vehicle)."""
    t0, t1 = FAULT_T, FAULT_T + 3.0
    cfg = fault_config(seed, {"links.mavlink.partitions": f"[[{t0}, {t1}]]"})
    rec = run_fleet("radio_cut", cfg, out, poses=True)
    alt = cfg.vehicles.altitude_m
    hold, land, lost, knows, again, up = {}, {}, {}, {}, {}, {}
    for i in range(1, rec.n + 1):
        track = rec.probe.poses.get(i, [])
        hold[i] = first_still(track, t0) - t0
        land[i] = first_below(track, t0, alt - 0.05) - t0
        st = [s for s in rec.probe.status if s.agent == i]
        lost[i] = any(not s.link_ok for s in st if t0 <= s.t <= t1 + 0.5)
        ev = [
            t
            for t, a, k, d in rec.observer.events
            if a == i
            and t >= t0
            and (k == "vehicle_held" or (k == "vehicle" and "mode=OFFBOARD" not in d))
        ]
        knows[i] = ev[0] - t0 if ev else math.nan
        back = [s.t for s in st if s.t > t1 and s.mode == "OFFBOARD" and s.armed]
        again[i] = back[0] - t1 if back else math.nan
        up[i] = next((t for t, _, _, z in track if t > t1 + 0.5 and z > alt - 0.05), math.nan) - t1
    counters = watchdog_counts(rec)
    rec_s = recovery_time(rec.series(), t0, t1, rec.n, cfg.fleet.d_star, TOL)

    def show(d: Mapping[int, float]) -> str:
        return ", ".join(f"{i}: {fmt(v)}" for i, v in d.items())

    checks = [
        Check(
            "hold_after_0.5s",
            all(0.4 <= v <= 0.75 for v in hold.values()),
            f"vehicle stops [s after the cut] {show(hold)} (expected 0.5, +<=0.25)",
        ),
        Check(
            "land_after_2s",
            all(1.9 <= v <= 2.4 for v in land.values()),
            f"descent below {alt - 0.05:.2f} m [s after the cut] {show(land)} "
            "(expected 2.0 + 0.1 for 5 cm at 0.5 m/s)",
        ),
        Check(
            "watchdog_counted",
            all((h or 0) >= 1 and (la or 0) >= 1 for h, la in counters.values()),
            f"world (holds, lands) per vehicle {counters}",
        ),
        Check(
            "link_loss_reported",
            all(lost.values()),
            f"VehicleStatus link_ok=False seen during the cut: {lost}",
        ),
        Check(
            "agent_knows",
            all(math.isfinite(v) for v in knows.values()),
            f"first 'vehicle_held' or non-OFFBOARD 'vehicle' event [s after the cut] {show(knows)}",
        ),
        Check(
            "vehicles_back",
            all(math.isfinite(v) for v in again.values())
            and all(math.isfinite(v) for v in up.values()),
            f"OFFBOARD again [s after the link returned] {show(again)}; back at altitude "
            f"{show(up)}",
        ),
        Check(
            "formation_back",
            math.isfinite(rec_s),
            f"formation back {fmt(rec_s)} s after the link returned",
        ),
    ]
    notes = [
        f"stop {fmt(min(hold.values()))}-{fmt(max(hold.values()))} s, descent "
        f"{fmt(min(land.values()))}-{fmt(max(land.values()))} s after cut",
        f"agents told {fmt(max(knows.values()))} s after cut",
        f"OFFBOARD again {fmt(max(again.values()))} s after link return",
    ]
    params = f"links.mavlink partitions [[{t0:.0f}, {t1:.0f}]] (all vehicles)"
    return finish("radio_cut", params, rec, base, checks, notes, rec_s)


def mocap(seed: int, out: Path, base: RunRecord) -> FaultResult:
    """Mocap noise 1 cm, 30 % of frames dropped, and 400 ms gaps every 2.5 s from t = 4 s."""
    gaps, cfg = MOCAP_GAPS, fault_config(seed, MOCAP)
    rec = run_virtual("mocap", cfg, out)
    t_end, (tx, ty) = rec.marks["stop"], rec.target

    def x_err(t0: float, t1: float) -> float:
        errs = [
            math.hypot(m.x_hat - tx, m.y_hat - ty)
            for m, _ in rec.probe.telemetry
            if t0 <= m.t <= t1
        ]
        return max(errs, default=math.nan)

    run_err, tail_err = x_err(3.0, t_end), x_err(t_end - TAIL_S, t_end)
    betas = [m.beta_hat for m, _ in rec.probe.telemetry if m.t >= 3.0]
    slot = min(TWO_PI / rec.n, 0.5 * math.pi)  # an agent past its neighbour reads β̂ < 0
    in_range = bool(betas) and all(-slot <= b < TWO_PI for b in betas)
    main = rec.processes.get("world", {}).get("main", {})
    dropped, cut = main.get("mocap.dropped", 0), main.get("link.mocap.dropped_partition", 0)
    checks = [
        Check(
            "estimates_bounded",
            run_err < 0.15 and tail_err < TOL * cfg.fleet.d_star and in_range,
            f"max |x_hat - x| from t = 3 s {run_err:.3f} m (< 0.15: a 0.4 s gap is "
            "dead-reckoned along the commands sent), in the last "
            f"{TAIL_S:.0f} s {tail_err:.3f} m (< {TOL * cfg.fleet.d_star:.2f}, the formation's"
            f" distance tolerance); beta_hat in [-2pi/N, 2pi): {in_range}",
        ),
        Check(
            "gaps_seen",
            dropped > 0 and cut > 0,
            f"world dropped {dropped} frames at random and {cut} in the gaps",
        ),
    ]
    rec_s = recovery_time(rec.series(), gaps[0][0], gaps[-1][1], rec.n, cfg.fleet.d_star, NOISY)
    notes = [
        f"x_hat off by up to {run_err:.2f} m in the gaps, {tail_err:.3f} m at the end",
        f"formed (10 %) from t = {fmt(converge_time(rec), '.1f')} s",
        f"({NOISY:.0%}) from t = {fmt(converge_time(rec, NOISY), '.1f')} s",
    ]
    params = "sensors.mocap_noise_std_m=0.01, mocap_dropout_p=0.3, "
    params += "links.mocap gaps 0.4 s at t=4, 6.5, 9, 11.5 s"
    return finish("mocap", params, rec, base, checks, notes, rec_s, tol=NOISY)


OFFSETS: dict[int, float] = {2: 0.06, 4: -0.04}


def beta_bias(rec: RunRecord, t0: float) -> tuple[dict[int, float], dict[int, float], float]:
    """Over accesses after t0 (true time): per agent, mean (β̂_i − β_i) and mean
    (β_i − 2π/N), β_i the true angle interpolated from the poses; and the mean ω announced."""
    tx, ty = rec.target
    tracks = {i: np.array(ps) for i, ps in rec.observer.poses.items()}
    theta = {
        i: (a[:, 0], np.unwrap(np.arctan2(a[:, 2] - ty, a[:, 1] - tx))) for i, a in tracks.items()
    }

    def beta(i: int, t: float) -> float:  # counterclockwise from agent i to i + 1, in [0, 2π)
        return float((np.interp(t, *theta[i % rec.n + 1]) - np.interp(t, *theta[i])) % TWO_PI)

    est, true, omegas = {}, {}, []
    for i in range(1, rec.n + 1):
        d = rec.offsets.get(i, 0.0)
        acc = [a for a in rec.probe.accesses.get(i, []) if a.t - d >= t0 and a.beta_hat is not None]
        errs = [a.beta_hat - beta(i, a.t - d) for a in acc if a.beta_hat is not None]
        devs = [beta(i, a.t - d) - TWO_PI / rec.n for a in acc]
        omegas += [a.omega for a in acc]
        est[i] = float(np.mean(errs)) if errs else math.nan
        true[i] = float(np.mean(devs)) if devs else math.nan
    return est, true, float(np.mean(omegas)) if omegas else math.nan


def offsets_of(rec: RunRecord) -> dict[int, float]:
    """Each agent's clock offset estimated from its telemetry stamps vs their arrival here."""
    return {
        i: estimate_offset([(m.t, arr) for m, arr in rec.probe.telemetry if m.agent == i])
        for i in range(1, rec.n + 1)
    }


def clock_offset(seed: int, out: Path, base: RunRecord) -> FaultResult:
    """Agents' clocks skewed by tens of ms: the bias of β̂ and of the formation with
    ``clock.sync`` off, then the same skew with the agents synchronised before t = 0."""
    start, n = time.monotonic(), N
    delta = {i: OFFSETS.get(i, 0.0) for i in range(1, n + 1)}
    cfg = fault_config(seed, {"clock.sync": "false"})
    rec = run_virtual("clock_offset", cfg, out, offsets=OFFSETS)
    t_from = rec.marks["stop"] - 2 * TAIL_S
    est, true, omega = beta_bias(rec, t_from)
    b_est, b_true, _ = beta_bias(base, t_from)
    pred = {i: omega * (delta[i] - delta[i % n + 1]) for i in range(1, n + 1)}
    seen = offsets_of(rec)  # the launcher's view of the skew, from the telemetry stamps
    rec2 = run_virtual("clock_offset_synced", fault_config(seed), out, offsets=OFFSETS)
    clocks = {i: rec2.agent_metrics(i).get("clock", {}) for i in range(1, n + 1)}
    theta = {i: float(c.get("offset_s", math.nan)) for i, c in clocks.items()}
    residual = {i: delta[i] + theta[i] for i in range(1, n + 1)}  # what sync left over
    rec2.offsets = {i: r for i, r in residual.items() if math.isfinite(r)}
    est2, true2, _ = beta_bias(rec2, t_from)

    def worst(d: Mapping[int, float]) -> float:
        return max(abs(v) for v in d.values())

    def excess(d: Mapping[int, float], base: Mapping[int, float]) -> float:
        return max(worst(d) - worst(base), 0.0)

    def show(d: Mapping[int, float], spec: str = "+.3f") -> str:
        return ", ".join(f"{i}: {v:{spec}}" for i, v in d.items())

    checks = [
        Check(
            "beta_hat_bias",
            worst(est) > worst(b_est) + 0.05,
            f"mean beta_hat - beta [rad] per agent {show(est)}; baseline {show(b_est)}; "
            f"naive omega*(d_i - d_j) {show(pred)} (omega {omega:.3f})",
        ),
        Check(
            "formation_bias",
            worst(true) > worst(b_true) + 0.05,
            f"mean beta - 2pi/N [rad] {show(true)}; baseline {show(b_true)}; skewed run "
            + formation_check(rec, TOL).detail,
        ),
        Check(
            "offsets_estimated",
            all(c.get("synced") for c in clocks.values())
            and all(abs(r) < 0.002 for r in residual.values()),
            f"agents' own offsets to the world's clock [s] {show(theta, '+.4f')} (true skew "
            f"{show(delta, '+.3f')}; left over {show(residual, '+.4f')}, < 2 ms); the "
            f"launcher saw {show(seen, '+.4f')} in the unsynchronised run",
        ),
        # the skew's share of the bias is what lies above the unskewed baseline's
        Check(
            "mitigated",
            excess(est2, b_est) <= 0.25 * excess(est, b_est)
            and excess(true2, b_true) <= 0.25 * excess(true, b_true)
            and worst(est2) <= worst(b_est) + 0.05,
            f"synchronised (the bias above the baseline's at least 4x smaller, and within "
            f"0.05 rad of the baseline): beta_hat - beta {show(est2)}, beta - 2pi/N "
            f"{show(true2)}; above the baseline: beta_hat {excess(est2, b_est):.3f} rad "
            f"(unsynchronised {excess(est, b_est):.3f}), beta {excess(true2, b_true):.3f} rad "
            f"(unsynchronised {excess(true, b_true):.3f})",
        ),
    ]
    data2, lost2 = data_check(rec2)
    checks += [replace(c, name=f"{c.name}_synced_run") for c in (data2, process_check(rec2))]
    notes = [
        f"beta_hat bias up to {worst(est):.3f} rad unsynchronised (baseline "
        f"{worst(b_est):.3f}; naive omega*delta {worst(pred):.3f})",
        f"agents synchronised within {worst(residual) * 1e3:.2f} ms",
        f"then: {worst(est2):.3f} rad",
    ]
    params = "--clock-offset agent 2 +60 ms, agent 4 -40 ms; clock.sync off, then on"
    wall, mission = time.monotonic() - start, formation_check(rec2, TOL, "formation_synced_run")
    res = finish(
        "clock_offset", params, rec, base, checks, notes, wall_s=wall, mission=mission, also=[rec2]
    )
    return replace(res, data_lost=res.data_lost + lost2)

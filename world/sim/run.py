"""``circumnav sim run``: one scenario from flags or a TOML file, its metrics printed.

TOML keys are the long flags with ``_`` for ``-`` (``n``, ``kappa``, ``alpha``, ``rule``,
``d_star``, ``reading``, ``min_dwell``, ``target = [x, y]``, ``positions = [[x, y], ...]``,
``seed``, ``mode``, ``r_min``, ``r_max``, ``unsorted``, ``horizon``, ``download_age``, ``t0``,
``min_separation``, ``fresh_bearing``),
at the top level or under ``[sim]``.  Unknown keys are errors naming the key.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import tomllib
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from agent.core.geometry import Vec
from agent.core.params import ControlParams, RuleAParams, RuleCParams
from world.sim.metrics import closest_pair, winding_number
from world.sim.scenario import (
    Scenario,
    off_circle_positions,
    on_circle_angles,
    positions_from_angles,
)

DEFAULTS: dict[str, Any] = {
    "n": 5,
    "kappa": 1.0,
    "alpha": 0.5,
    "rule": "B",
    "d_star": 1.0,
    "reading": "bound",
    "min_dwell": 1e-3,
    "target": [0.0, 0.0],
    "positions": None,
    "seed": 0,
    "mode": "circle",
    "r_min": 1.5,
    "r_max": 3.0,
    "unsorted": False,
    "horizon": 25.0,
    "download_age": 0.0,
    "t0": "snapshot",
    "min_separation": 0.0,
    "fresh_bearing": False,
    "lookahead": 1.0,
}


def add_run_arguments(ap: argparse.ArgumentParser) -> None:
    ap.add_argument("config", nargs="?", help="TOML file with the keys below (optional)")
    ap.add_argument("--n", type=int, help="number of agents N (5)")
    ap.add_argument("--kappa", type=float, help="gain κ [1/s] (1.0)")
    ap.add_argument("--alpha", type=float, help="offset α [rad] (0.5)")
    ap.add_argument("--rule", choices=["A", "B", "C"], help="cloud-access rule (B)")
    ap.add_argument("--d-star", type=float, help="desired distance D* [m] (1.0)")
    ap.add_argument("--reading", choices=["bound", "literal"], help="Rule A eq. (22) reading")
    ap.add_argument("--min-dwell", type=float, help="minimum interval between accesses [s]")
    ap.add_argument("--target", help="target position 'x,y' [m] (0,0)")
    ap.add_argument("--positions", help="initial positions 'x1,y1 x2,y2 ...' [m]")
    ap.add_argument("--seed", type=int, help="seed of the random initial positions (0)")
    ap.add_argument(
        "--mode",
        choices=["circle", "planar"],
        help="random start on the circle (VII-A) or off it (VII-B)",
    )
    ap.add_argument("--r-min", type=float, help="planar mode: min start radius / D* (1.5)")
    ap.add_argument("--r-max", type=float, help="planar mode: max start radius / D* (3.0)")
    ap.add_argument(
        "--unsorted",
        action="store_true",
        default=None,
        help="circle mode: do not number agents counterclockwise",
    )
    ap.add_argument("--horizon", type=float, help="T [s] (25)")
    ap.add_argument("--download-age", type=float, help="age of every download [s] (0)")
    ap.add_argument("--t0", choices=["snapshot", "sequential"], help="cloud at t = 0")
    ap.add_argument(
        "--min-separation",
        type=float,
        help="the separation guard (not the paper), as a fraction of 2π/N like the fleet "
        "config's fleet.min_separation (0: off, the paper's law; deployments use 0.15)",
    )
    ap.add_argument(
        "--fresh-bearing",
        action="store_true",
        default=None,
        help="measure the bearing at every cloud access (not the paper; deployments do): "
        "keeps the ring's order off the circle",
    )
    ap.add_argument(
        "--lookahead",
        type=float,
        help="Rule C's lookahead ℓ (C0) in units of η*(N): the hold is computed from where the "
        "gap will stand after η/κ s, (β̂ + η b_j)/(1 + η); 0 is the paper's (8a) (1)",
    )
    ap.add_argument("--out", help="folder for record.json and figures (optional)")


def _vec(text: str, key: str) -> list[float]:
    try:
        x, y = (float(v) for v in text.split(","))
    except ValueError:
        raise SystemExit(f"error: {key} = {text!r}: expected 'x,y'") from None
    return [x, y]


def resolve(args: argparse.Namespace) -> dict[str, Any]:
    cfg = dict(DEFAULTS)
    if args.config:
        with open(args.config, "rb") as fh:
            data = tomllib.load(fh)
        data = data.get("sim", data)
        for k, v in data.items():
            if k not in DEFAULTS:
                raise SystemExit(
                    f"error: {args.config}: unknown key {k!r}; expected one of {sorted(DEFAULTS)}"
                )
            cfg[k] = v
    for k in DEFAULTS:
        v = getattr(args, k, None)
        if v is None:
            continue
        if k == "target":
            v = _vec(v, "--target")
        elif k == "positions":
            v = [_vec(p, "--positions") for p in v.split()]
        cfg[k] = v
    return cfg


def build(cfg: dict[str, Any]) -> Scenario:
    try:
        params = ControlParams(
            n=int(cfg["n"]),
            d_star=float(cfg["d_star"]),
            kappa=float(cfg["kappa"]),
            alpha=float(cfg["alpha"]),
            rule=cfg["rule"],
            min_dwell=float(cfg["min_dwell"]),
            rule_a=RuleAParams(reading=cfg["reading"]),
            min_separation=float(cfg["min_separation"]) * 2.0 * math.pi / int(cfg["n"]),
            fresh_bearing=bool(cfg["fresh_bearing"]),
            rule_c=RuleCParams(lookahead=float(cfg["lookahead"])),
        )
        target = (float(cfg["target"][0]), float(cfg["target"][1]))
        rng = np.random.default_rng(int(cfg["seed"]))
        if cfg["positions"] is not None:
            pos = tuple((float(p[0]), float(p[1])) for p in cfg["positions"])
            params = replace(params, n=len(pos)) if len(pos) != params.n else params
        elif cfg["mode"] == "circle":
            th = on_circle_angles(rng, params.n, sort=not cfg["unsorted"])
            pos = positions_from_angles(target, params.d_star, th)
        elif cfg["mode"] == "planar":
            pos = off_circle_positions(
                rng, target, params.n, cfg["r_min"] * params.d_star, cfg["r_max"] * params.d_star
            )
        else:
            raise ValueError(f"mode = {cfg['mode']!r}: expected 'circle' or 'planar'")
        return Scenario(
            params,
            target,
            pos,
            horizon=float(cfg["horizon"]),
            t0=cfg["t0"],
            download_age=float(cfg["download_age"]),
        )
    except ValueError as exc:
        raise SystemExit(f"error: {exc}") from None


def order_report(scn: Scenario, final: Sequence[Vec], m0: int) -> list[str]:
    """What became of the ring's order: the final winding number against the initial one (an
    agent that passed its neighbour on the way changes it), and the closest two vehicles.

    With winding m, consensus drives every β_i to 2πm/N: for m > 1 the vehicles still stand
    on the circle, but each follows a neighbour m slots ahead, and when gcd(m, N) > 1 (an even
    N with m = 2) two of them converge onto the same point."""
    from world.sim.reference import true_angles

    m = winding_number(true_angles(scn.target, list(final)))
    i, k, d = closest_pair(final)
    out = []
    if m != m0:
        shared = math.gcd(m, scn.params.n) > 1
        out.append(
            f"the ring's order changed on the way: final winding m={m} (initially {m0}); the "
            f"angles go to 2π·{m}/N"
            + (", where vehicles share positions" if shared else "")
        )
    out.append(f"closest two vehicles at the end: {i} and {k}, {d:.3f} m apart")
    return out


def run_from_args(args: argparse.Namespace) -> int:
    from world.sim.figures import plot_angles, plot_planar
    from world.sim.reference import simulate

    cfg = resolve(args)
    scn = build(cfg)
    res = simulate(scn, int(cfg["seed"]), trace=bool(args.out))
    r = res.record
    p = scn.params
    dist = [
        math.hypot(y[0] - scn.target[0], y[1] - scn.target[1]) - p.d_star
        for y in res.final_positions
    ]
    print(
        f"N={p.n} rule {p.rule} κ={p.kappa} α={p.alpha} D*={p.d_star} T={scn.horizon} s "
        f"(winding m={r.winding}{', degenerate' if r.degenerate else ''})"
    )
    if r.converged:
        print(f"  converged: t_c = {r.t_c:.3f} s")
    else:
        print("  NOT converged within T")
    print(
        f"  accesses before t_c {r.accesses_before}, after {r.accesses_after}; "
        f"frequency before {r.freq_before_hz:.2f} Hz, after {r.freq_after_hz:.2f} Hz, "
        f"overall {r.freq_total_hz:.2f} Hz (fleet)"
    )
    print(
        f"  measurements {r.measurements}, min interval {r.min_interval:.4g} s, "
        f"min-dwell binds {r.dwell_binds}"
    )
    print(
        f"  final max |β_i − 2πm/N| = {r.final_angle_error:.3e} rad; "
        f"max |‖y_i − x‖ − D*| = {max(abs(d) for d in dist):.3e} m"
    )
    for line in order_report(scn, res.final_positions, r.winding):
        print("  " + line)
    if args.out:
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        (out / "record.json").write_text(json.dumps(r.as_dict(), indent=2))
        assert res.trace is not None
        plot_angles(
            res.trace,
            p.n,
            f"β_i(t), rule {p.rule}",
            out / "beta.png",
            2 * math.pi * r.winding / p.n,
        )
        plot_planar(res.trace, p.n, scn.target, out / "planar.png", f"rule {p.rule}")
        print(f"wrote {out}/record.json, beta.png, planar.png", file=sys.stderr)
    return 0

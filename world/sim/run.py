"""``circumnav sim run``: one scenario of a fleet config, simulated exactly, its metrics printed.

The scenario is the deployment config that ``circumnav up`` reads (:mod:`deploy.base.config`,
the same typed loader, defaults and errors): ``[fleet]`` (N, gains, rule, D*, minimum dwell,
separation guard, fresh bearing, Rule A and C constants), ``[target]``, ``[initial]`` (seed,
annulus, explicit positions) and ``[sim]`` (mode, horizon, download age, start-up convention).
Every flag is an override of one of those keys, applied after ``--set KEY=VALUE``.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from agent.core.geometry import Vec
from world.sim.metrics import closest_pair, winding_number
from world.sim.scenario import Scenario, on_circle_angles, positions_from_angles

DESCRIPTION = (
    "Simulate one scenario of a fleet config exactly and print its metrics. The scenario is "
    "the config `circumnav up` reads (default: the embedded default fleet): [fleet], "
    "[target], [initial] and [sim]; every flag overrides one key, after --set. Defaults "
    "are the fleet's since the config was unified: kappa 0.2 and alpha 0.4 (before: 1 and "
    "0.5), the separation guard fleet.min_separation = 0.15 and fleet.fresh_bearing = on "
    "(before: off), starts drawn off the circle from [initial] (seed 1, radii 2-3 m; "
    "before: on the circle, seed 0) and T = run.duration_s = 120 s (before: 25 s). "
    "`--kappa 1 --alpha 0.5 --min-separation 0 --fresh-bearing off --mode circle --seed 0 "
    "--horizon 25` is the old default run."
)

# flag -> the config key it overrides
KEYS = {
    "n": "fleet.n",
    "kappa": "fleet.kappa",
    "alpha": "fleet.alpha",
    "rule": "fleet.rule",
    "d_star": "fleet.d_star",
    "reading": "fleet.rule_a.reading",
    "min_dwell": "fleet.min_dwell_s",
    "min_separation": "fleet.min_separation",
    "fresh_bearing": "fleet.fresh_bearing",
    "lookahead": "fleet.rule_c.lookahead",
    "seed": "initial.seed",
    "r_min": "initial.radius_min",
    "r_max": "initial.radius_max",
    "mode": "sim.mode",
    "unsorted": "sim.unsorted",
    "horizon": "sim.horizon_s",
    "download_age": "sim.download_age_s",
    "t0": "sim.t0",
    "first_accesses": "sim.first_accesses",
    "t0_omega": "sim.t0_omega",
}


def add_run_arguments(ap: argparse.ArgumentParser) -> None:
    ap.add_argument("config", nargs="?", help="fleet TOML (default: the embedded default fleet)")
    ap.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a config key, e.g. --set fleet.kappa=1 (repeatable)",
    )
    ap.add_argument("--n", type=int, help="fleet.n: number of agents N")
    ap.add_argument("--kappa", type=float, help="fleet.kappa: gain κ [1/s]")
    ap.add_argument("--alpha", type=float, help="fleet.alpha: offset α")
    ap.add_argument("--rule", choices=["A", "B", "C"], help="fleet.rule: cloud-access rule")
    ap.add_argument("--d-star", type=float, help="fleet.d_star: desired distance D* [m]")
    ap.add_argument("--reading", choices=["bound", "literal"], help="fleet.rule_a.reading")
    ap.add_argument(
        "--min-dwell",
        type=float,
        help="fleet.min_dwell_s: shortest interval between two accesses [s] (1 ms; it binds "
        "for Rule A at larger N, whose shortest interval is 0.28 ms at N = 20)",
    )
    ap.add_argument("--target", help="target.x, target.y: 'x,y' [m]")
    ap.add_argument("--positions", help="initial.positions (and fleet.n): 'x1,y1 x2,y2 ...' [m]")
    ap.add_argument("--seed", type=int, help="initial.seed: seed of the random starts")
    ap.add_argument(
        "--mode",
        choices=["circle", "planar"],
        help="sim.mode: starts on the circle (VII-A) or off it, where [initial] puts them",
    )
    ap.add_argument("--r-min", type=float, help="initial.radius_min: planar starts [m]")
    ap.add_argument("--r-max", type=float, help="initial.radius_max: planar starts [m]")
    ap.add_argument(
        "--unsorted",
        action="store_true",
        default=None,
        help="sim.unsorted: circle mode, do not number agents counterclockwise",
    )
    ap.add_argument("--horizon", type=float, help="sim.horizon_s: T [s] (run.duration_s)")
    ap.add_argument("--download-age", type=float, help="sim.download_age_s [s]")
    ap.add_argument("--t0", choices=["snapshot", "sequential"], help="sim.t0: cloud at t = 0")
    ap.add_argument(
        "--first-accesses",
        choices=["in_turn", "at_once"],
        help="sim.first_accesses: the t = 0 accesses in index order, or all reading the cloud "
        "as it was before them",
    )
    ap.add_argument(
        "--t0-omega",
        choices=["alpha", "alpha_beta"],
        help="sim.t0_omega: ω of the t = 0 snapshot rows, κα or κ(α + β_j(0))",
    )
    ap.add_argument(
        "--min-separation",
        type=float,
        help="fleet.min_separation: the separation guard (not the paper), a fraction of 2π/N "
        "(0: off, the paper's law)",
    )
    ap.add_argument(
        "--fresh-bearing",
        nargs="?",
        const="on",
        choices=["auto", "on", "off"],
        help="fleet.fresh_bearing: measure the bearing at every cloud access (not the paper; "
        "'off' is the paper)",
    )
    ap.add_argument(
        "--lookahead",
        type=float,
        help="fleet.rule_c.lookahead: Rule C's ℓ (C0) in units of η*(N); 0 is the paper's (8a)",
    )
    ap.add_argument("--out", help="folder for record.json and figures (optional)")


def _pair(text: str, flag: str) -> str:
    try:
        x, y = (float(v) for v in text.split(","))
    except ValueError:
        raise SystemExit(f"error: {flag} = {text!r}: expected 'x,y'") from None
    return f"[{x!r}, {y!r}]"


def overrides(args: argparse.Namespace) -> dict[str, str]:
    """The dotted-key overrides of ``--set`` and then of the flags (TOML value text)."""
    from deploy.base.config import parse_override

    out = dict(parse_override(s) for s in args.set)
    for flag, key in KEYS.items():
        v = getattr(args, flag, None)
        if v is not None:
            out[key] = json.dumps(v) if isinstance(v, str | bool) else repr(v)
    if args.target is not None:
        x, y = json.loads(_pair(args.target, "--target"))
        out["target.x"], out["target.y"] = repr(x), repr(y)
    if args.positions is not None:
        pairs = [_pair(p, "--positions") for p in args.positions.split()]
        out["initial.positions"] = "[" + ", ".join(pairs) + "]"
        out["fleet.n"] = str(len(pairs))
    return out


def load(args: argparse.Namespace):  # type: ignore[no-untyped-def]
    """The typed config of the command line; a bad key or value exits with status 2."""
    from deploy.base.config import ConfigError, load_config

    try:
        return load_config(args.config, overrides(args))
    except (ConfigError, OSError) as exc:
        print(f"config error: {exc}", file=sys.stderr)
        raise SystemExit(2) from None


def build(cfg) -> Scenario:  # type: ignore[no-untyped-def]
    """The scenario of a :class:`deploy.base.config.DeployConfig`."""
    from deploy.base.session import control_params, initial_positions

    p = control_params(cfg)
    target = (cfg.target.x, cfg.target.y)
    sim = cfg.sim
    if sim.mode == "circle" and cfg.initial.positions is None:
        th = on_circle_angles(np.random.default_rng(cfg.initial.seed), p.n, not sim.unsorted)
        pos = positions_from_angles(target, p.d_star, th)
    else:
        pos = initial_positions(cfg)
    return Scenario(
        p,
        target,
        tuple((float(x), float(y)) for x, y in pos),
        horizon=sim.horizon_s if sim.horizon_s is not None else cfg.run.duration_s,
        t0=sim.t0,
        download_age=sim.download_age_s,
        first_accesses=sim.first_accesses,
        t0_omega=sim.t0_omega,
    )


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
            f"angles go to 2π·{m}/N, and t_c is judged against them"
            + (", where vehicles share positions" if shared else "")
        )
    out.append(f"closest two vehicles at the end: {i} and {k}, {d:.3f} m apart")
    return out


def run_from_args(args: argparse.Namespace) -> int:
    from world.sim.reference import simulate

    cfg = load(args)
    try:
        scn = build(cfg)
    except ValueError as exc:
        raise SystemExit(f"error: {exc}") from None
    res = simulate(scn, cfg.initial.seed, trace=bool(args.out))
    print_run(scn, res)
    if args.out:
        write_outputs(Path(args.out), scn, res)
    return 0


def print_run(scn: Scenario, res) -> None:  # type: ignore[no-untyped-def]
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
    for line in order_report(scn, res.final_positions, r.winding_initial):
        print("  " + line)


def write_outputs(out: Path, scn: Scenario, res) -> None:  # type: ignore[no-untyped-def]
    from world.sim.figures import plot_angles, plot_planar

    r, p = res.record, scn.params
    out.mkdir(parents=True, exist_ok=True)
    (out / "record.json").write_text(json.dumps(r.as_dict(), indent=2))
    assert res.trace is not None
    beta = 2 * math.pi * r.winding / p.n
    plot_angles(res.trace, p.n, f"β_i(t), rule {p.rule}", out / "beta.png", beta)
    plot_planar(res.trace, p.n, scn.target, out / "planar.png", f"rule {p.rule}")
    print(f"wrote {out}/record.json, beta.png, planar.png", file=sys.stderr)

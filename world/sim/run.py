"""``circumnav sim run``: one scenario of a fleet config, simulated exactly, its metrics printed.

The scenario is the config ``circumnav up`` reads (:mod:`deploy.base.config`: the same loader,
defaults and errors); every flag overrides one key of it, after ``--set KEY=VALUE``.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:  # the command line is built from this module: it imports nothing heavy
    from world.sim.scenario import Scenario

DESCRIPTION = (
    "Simulate one scenario of a fleet config exactly and print its metrics. The scenario is the "
    "config `circumnav up` reads (default: the embedded fleet); every flag overrides one key, "
    "after --set. `--kappa 1 --alpha 0.5 --min-separation 0 --fresh-bearing off --mode circle "
    "--seed 0 --horizon 25` is Section VII-A's run."
)

# flag -> (the config key it overrides, its type or choices, help)
FLAGS: dict[str, tuple[str, Any, str]] = {
    "n": ("fleet.n", int, "number of agents N"),
    "kappa": ("fleet.kappa", float, "gain κ [1/s]"),
    "alpha": ("fleet.alpha", float, "offset α"),
    "rule": ("fleet.rule", ["A", "B", "C"], "cloud-access rule"),
    "d_star": ("fleet.d_star", float, "desired distance D* [m]"),
    "reading": ("fleet.rule_a.reading", ["bound", "literal"], "Rule A's reading of eq. (22)"),
    "min_dwell": ("fleet.min_dwell_s", float, "shortest interval between two accesses [s]"),
    "min_separation": ("fleet.min_separation", float, "guard (not the paper), × 2π/N; 0: off"),
    "fresh_bearing": ("fleet.fresh_bearing", ["auto", "on", "off"], "bearing at every access"),
    "lookahead": ("fleet.rule_c.lookahead", float, "Rule C's ℓ (C0), × η*(N); 0: eq. (8a)"),
    "seed": ("initial.seed", int, "seed of the random starts"),
    "r_min": ("initial.radius_min", float, "planar starts [m]"),
    "r_max": ("initial.radius_max", float, "planar starts [m]"),
    "mode": ("sim.mode", ["circle", "planar"], "starts on the circle (VII-A) or off it"),
    "unsorted": ("sim.unsorted", bool, "circle mode: do not number agents counterclockwise"),
    "horizon": ("sim.horizon_s", float, "T [s] (run.duration_s)"),
    "download_age": ("sim.download_age_s", float, "age of every download [s]"),
    "t0": ("sim.t0", ["snapshot", "sequential"], "what the cloud holds at t = 0"),
    "first_accesses": ("sim.first_accesses", ["in_turn", "at_once"], "the t = 0 accesses"),
    "t0_omega": ("sim.t0_omega", ["alpha", "alpha_beta"], "ω of the t = 0 rows: κα, κ(α + β(0))"),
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
    for flag, (key, kind, text) in FLAGS.items():
        kw: dict[str, Any] = {"action": "store_true", "default": None}
        if kind is not bool:
            kw = {"choices": kind} if isinstance(kind, list) else {"type": kind}
        if flag == "fresh_bearing":  # a bare --fresh-bearing is "on"
            kw |= {"nargs": "?", "const": "on"}
        ap.add_argument("--" + flag.replace("_", "-"), help=f"{key}: {text}", **kw)
    ap.add_argument("--target", help="target.x, target.y: 'x,y' [m]")
    ap.add_argument("--positions", help="initial.positions (and fleet.n): 'x1,y1 x2,y2 ...' [m]")
    ap.add_argument("--out", help="folder for record.json and figures (optional)")


def _pair(text: str, flag: str) -> tuple[float, float]:
    try:
        x, y = (float(v) for v in text.split(","))
    except ValueError:
        raise SystemExit(f"error: {flag} = {text!r}: expected 'x,y'") from None
    return x, y


def overrides(args: argparse.Namespace) -> dict[str, str]:
    """The dotted-key overrides of ``--set`` and then of the flags (TOML value text)."""
    from deploy.base.config import parse_override

    out = dict(parse_override(s) for s in args.set)
    for flag, (key, _, _) in FLAGS.items():
        v = getattr(args, flag, None)
        if v is not None:
            out[key] = json.dumps(v) if isinstance(v, str | bool) else repr(v)
    if args.target is not None:
        x, y = _pair(args.target, "--target")
        out["target.x"], out["target.y"] = repr(x), repr(y)
    if args.positions is not None:
        pairs = [_pair(p, "--positions") for p in args.positions.split()]
        out["initial.positions"] = "[" + ", ".join(f"[{x!r}, {y!r}]" for x, y in pairs) + "]"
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
    from deploy.base.config import initial_positions
    from deploy.base.session import control_params
    from world.sim.experiment import initial_angles
    from world.sim.scenario import Scenario, positions_from_angles

    p = control_params(cfg)
    target = (cfg.target.x, cfg.target.y)
    sim = cfg.sim
    if sim.mode == "circle" and cfg.initial.positions is None:
        th = initial_angles(cfg.initial.seed, p.n, not sim.unsorted)
        pos = positions_from_angles(target, p.d_star, th)
    else:
        pos = initial_positions(cfg)
    start = tuple((float(x), float(y)) for x, y in pos)
    horizon = sim.horizon_s if sim.horizon_s is not None else cfg.run.duration_s
    conventions = {k: getattr(sim, k) for k in ("t0", "first_accesses", "t0_omega")}
    return Scenario(
        p, target, start, horizon=horizon, download_age=sim.download_age_s, **conventions
    )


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
    from world.sim.metrics import closest_pair

    r, p = res.record, scn.params
    dist = max(abs(math.dist(y, scn.target) - p.d_star) for y in res.final_positions)
    i, k, d = closest_pair(res.final_positions)
    print(
        f"N={p.n} rule {p.rule} κ={p.kappa} α={p.alpha} D*={p.d_star} T={scn.horizon} s "
        f"(winding m={r.winding}{', degenerate' if r.degenerate else ''})\n"
        + (f"  converged: t_c = {r.t_c:.3f} s\n" if r.converged else "  NOT converged within T\n")
        + f"  accesses before t_c {r.accesses_before}, after {r.accesses_after}; "
        f"frequency before {r.freq_before_hz:.2f} Hz, after {r.freq_after_hz:.2f} Hz, "
        f"overall {r.freq_total_hz:.2f} Hz (fleet)\n"
        f"  measurements {r.measurements}, min interval {r.min_interval:.4g} s, "
        f"min-dwell binds {r.dwell_binds}\n"
        f"  final max |β_i − 2πm/N| = {r.final_angle_error:.3e} rad; "
        f"max |‖y_i − x‖ − D*| = {dist:.3e} m"
    )
    if r.order_changed:  # an agent passed its neighbour: each now follows one m slots ahead
        print(
            f"  the ring's order changed on the way: final winding m={r.winding} (initially "
            f"{r.winding_initial}); the angles go to 2π·{r.winding}/N, and t_c is judged "
            "against them" + (", where vehicles share positions" if r.degenerate else "")
        )
    print(f"  closest two vehicles at the end: {i} and {k}, {d:.3f} m apart")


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

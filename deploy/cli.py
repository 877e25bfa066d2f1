"""The ``circumnav`` command: one entry point, a subcommand per job.

Subcommands import their work lazily so ``circumnav --help`` is instant and the simulator never
loads a transport.
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

Command = Callable[[argparse.Namespace], int]


def _lazy(module: str, run: Callable[[Any, argparse.Namespace], Any]) -> Command:
    """A subcommand that imports ``module`` only when it runs: ``run(module, args)``, whose
    int result is the exit status (anything else is 0)."""

    def command(args: argparse.Namespace) -> int:
        import importlib

        status = run(importlib.import_module(module), args)
        return status if isinstance(status, int) else 0

    return command


def _sim_paper(args: argparse.Namespace) -> int:
    from world.sim.native import start

    start()  # first: on a fresh install the kernel compiles in a child while the rest imports
    from world.sim.paper import PaperSettings, print_report, run_paper

    st = PaperSettings(runs=args.runs, seed0=args.seed0, figure_seed=args.figure_seed)
    out = Path(args.out)
    print_report(run_paper(st, out, progress=not args.no_progress))
    print(f"\nwrote {out}/summary.json, runs.csv and Figs. 2-4 (fig*.png)")
    return 0


def _sim_compare(args: argparse.Namespace) -> int:
    from world.sim.compare import Setting, main

    if args.lookahead < 0.0:
        raise SystemExit(f"error: --lookahead = {args.lookahead!r}: expected a number >= 0")
    given = ("n", "horizon", "download_age", "runs", "lookahead")
    st = Setting("custom", **{k: getattr(args, k) for k in given})
    main(Path(args.out), args.suite, st, progress=not args.no_progress)
    return 0


def _up(args: argparse.Namespace) -> int:
    from deploy.base.config import ConfigError
    from deploy.base.ports import busy_port
    from deploy.base.session import config_from_args
    from deploy.launch.up import run_up

    cfg = config_from_args(args)  # a bad config exits with status 2, naming the key
    if (busy := busy_port(cfg)) is not None:  # before anything starts
        print(f"error: {busy}", file=sys.stderr)
        return 2
    out = Path(args.out) if args.out else Path(cfg.run.out_dir)
    try:
        m = run_up(cfg, out, args.duration, not args.quiet, recording=not args.no_recording)
    except ConfigError as exc:  # found at start-up (a vehicle that never answered)
        print(f"config error: {exc}", file=sys.stderr)
        return 2
    return 1 if m.get("supervision", {}).get("failed") else 0  # a role that could not be kept


def _status(args: argparse.Namespace) -> int:
    from deploy.base.session import config_from_args
    from deploy.launch.status import StatusError, collect, format_status, resolve

    try:
        args.config, secrets = resolve(args.config, args.secrets)  # a run folder: its secrets
        cfg = config_from_args(args)
        print(format_status(cfg, collect(cfg, args.timeout, secrets)))
    except StatusError as exc:
        print(exc, file=sys.stderr)
        return 1
    return 0


def _bench_runtime(args: argparse.Namespace) -> int:
    from dataclasses import replace

    from deploy.bench.runtime import Plan, main

    def split(text: str | None, kind: type) -> tuple | None:  # type: ignore[type-arg]
        return None if text is None else tuple(kind(v) for v in text.split(",") if v)

    plan = Plan.quick() if args.quick else Plan()
    given = {
        "sizes": split(args.sizes, int),
        "duration": args.duration,
        "pairs": args.pairs,
        "access_duration": args.access_duration,
        "variants": split(args.sides, str),
    }
    main(Path(args.out), replace(plan, **{k: v for k, v in given.items() if v is not None}))
    return 0


def _bench_sim(bench: Any, a: argparse.Namespace) -> Any:
    return bench.main(Path(a.out), a.repeats, a.quick, a.baseline and Path(a.baseline))


def _bench_vehicles(vehicles: Any, a: argparse.Namespace) -> Any:
    virtual = None
    if a.virtual:
        from deploy.faults.virtual import VirtualFleet as virtual
    return vehicles.main(Path(a.out), a.duration, a.window, a.only, virtual, a.set)


def _bench_baseline(baseline: Any, a: argparse.Namespace) -> Any:
    sizes = [int(n) for n in a.sizes.split(",")]
    return baseline.main(Path(a.checkout), sizes, a.duration, a.pairs, Path(a.out), a.pose_hz)


def _faults(faults: Any, args: argparse.Namespace) -> int:
    doc = Path(args.doc) if args.doc else None
    return int(faults.main(Path(args.out), args.seed, args.only or (), doc, args.pauses))


def _set_option(p: argparse.ArgumentParser, text: str) -> None:
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help=text)


def _config_args(p: argparse.ArgumentParser, example: str) -> None:
    """The fleet TOML and its ``--set`` overrides, as every fleet command takes them."""
    p.add_argument("config", nargs="?", help="fleet TOML (default: the embedded default fleet)")
    _set_option(p, f"override a config key, e.g. --set {example} (repeatable)")


def _sim_parsers(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    sim = sub.add_parser("sim", help="the exact event-driven simulator")
    simsub = sim.add_subparsers(dest="sim_command", required=True, metavar="SIMCOMMAND")
    sp = simsub.add_parser(
        "paper",
        help="reproduce Section VII: the Rule A / Rule B table, Figs. 2-4",
        description="Runs Sections VII-A and VII-B, prints the table next to the paper's "
        "values and writes summary.json, runs.csv and PNG figures.",
    )
    sp.add_argument("--out", default="out/paper", help="output folder (default: out/paper)")
    sp.add_argument("--runs", type=int, default=100, help="initial conditions per rule (100)")
    sp.add_argument("--seed0", type=int, default=0, help="first seed (0); seeds seed0..")
    sp.add_argument("--figure-seed", type=int, default=0, help="seed of Figs. 2-3 (0)")
    sp.add_argument("--no-progress", action="store_true", help="no progress bar")
    sp.set_defaults(func=_sim_paper)

    from world.sim.run import DESCRIPTION, add_run_arguments

    sr = simsub.add_parser("run", help="simulate one scenario of a config", description=DESCRIPTION)
    add_run_arguments(sr)
    sr.set_defaults(func=_lazy("world.sim.run", lambda m, a: m.run_from_args(a)))

    rd = simsub.add_parser(
        "readings",
        help="eq. (22) read literally vs as the error bound: Rule A's rate and intervals",
    )
    rd.add_argument("--seed", type=int, default=0, help="initial condition (0)")
    rd.add_argument("--out", help="JSON output file (optional)")
    rd.set_defaults(
        func=_lazy("world.sim.readings", lambda m, a: m.main(a.out and Path(a.out), a.seed))
    )

    cp = simsub.add_parser(
        "compare",
        help="Rules A, B and C on the same seeds: table, paired tests, Pareto plot",
        description="Runs the three cloud-access rules on the same seeded initial conditions "
        "and writes compare.json, runs.jsonl and pareto_*.png.",
    )
    cp.add_argument("--out", default="out/compare", help="output folder (default out/compare)")
    cp.add_argument("--suite", action="store_true", help="base, 50 ms-old downloads, N=10, 20")
    cp.add_argument("--n", type=int, default=5, help="agents (5)")
    cp.add_argument("--horizon", type=float, default=25.0, help="T [s] (25)")
    cp.add_argument("--download-age", type=float, default=0.0, help="age of downloads [s]")
    cp.add_argument("--runs", type=int, default=100, help="seeds (100)")
    cp.add_argument(
        "--lookahead",
        type=float,
        default=1.0,
        help="Rule C's lookahead ℓ (1; 0: Rule C holding β̂ as (8a) does); also for --suite",
    )
    cp.add_argument("--no-progress", action="store_true", help="no progress bar")
    cp.set_defaults(func=_sim_compare)

    va = simsub.add_parser(
        "variants", help="Rule A's table under the readings of (25) the paper leaves open"
    )
    va.set_defaults(func=_lazy("world.sim.variants", lambda m, a: m.main()))

    su = simsub.add_parser(
        "startup",
        help="Rule A's VII-A table under each start-up convention (the cloud at t = 0)",
        description="Runs Rule A on the same starts under each sim.t0, sim.first_accesses "
        "and sim.t0_omega convention and prints a Markdown table.",
    )
    su.add_argument("--runs", type=int, default=100, help="starts, seeds 0.. (100)")
    su.set_defaults(func=_lazy("world.sim.startup", lambda m, a: m.main(a.runs)))

    mb = simsub.add_parser(
        "membership",
        help="an agent leaves the ring and comes back: the formation re-forms (a figure)",
        description="N = 5 (the default fleet's gains, Rule B); agent 3 leaves at 60 s, the "
        "ring drops it a grace later, it comes back at 140 s; writes membership.png and "
        "summary.json and prints the spacing error before the leave, the join and at the end.",
    )
    mb.add_argument("--out", default="out/membership", help="output folder (out/membership)")
    for flag, kind, default, what in (
        ("--n", int, 5, "agents"),
        ("--agent", int, 3, "the agent that leaves and comes back"),
        ("--leave", float, 60.0, "when it leaves [s]"),
        ("--join", float, 140.0, "when it comes back [s]; < 0: never"),
        ("--horizon", float, 240.0, "T [s]"),
        ("--grace", float, 3.0, "from the leave to the ring's change [s]"),
        ("--seed", int, 1, "seed of the starts"),
    ):
        mb.add_argument(flag, type=kind, default=default, help=f"{what} ({default})")
    mb.add_argument("--rule", choices=("A", "B", "C"), default="B", help="access rule (B)")
    mb.add_argument("--join-position", help="X,Y [m] or gap (default: where it left)")
    mb.set_defaults(func=_lazy("world.sim.membership", lambda m, a: m.main(a)))


def _fleet_parsers(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    up = sub.add_parser(
        "up",
        help="start a whole fleet (router, cloud, world, radios, agents) and run it",
        description="Starts every process of the fleet, runs it for the configured time (or "
        "until Ctrl-C), stops it in order and leaves a run folder.",
    )
    _config_args(up, "fleet.kappa=0.3")
    up.add_argument("--duration", type=float, help="seconds to run (default: run.duration_s)")
    up.add_argument("--out", help="parent folder of the run folder (default: run.out_dir)")
    up.add_argument("--quiet", action="store_true", help="no live progress lines")
    up.add_argument("--no-recording", action="store_true", help="do not write a rerun recording")
    up.set_defaults(func=_up)

    st = sub.add_parser(
        "status",
        help="the live cloud table (Table I) and the live processes",
        description="CONFIG may be a run folder: its config.toml and secrets/ are used.",
    )
    _config_args(st, "zenoh.router=tcp/127.0.0.1:7450")
    st.add_argument("--timeout", type=float, default=2.0, help="seconds to wait for answers")
    st.add_argument(
        "--secrets",
        help="the run's secrets folder (RUN_DIR/secrets; found by itself given RUN_DIR)",
    )
    st.set_defaults(func=_status)

    vw = sub.add_parser(
        "view",
        help="open a run's rerun recording (RUN/recording.rrd) in the rerun viewer",
        description="Without a display (DISPLAY, WAYLAND_DISPLAY), or with --print, lists the "
        "recording's entity paths instead (docs/VEHICLES.md, Debugging a run).",
    )
    vw.add_argument("run", type=Path, help="a run folder of `circumnav up` (runs/<time>-<fleet>)")
    vw.add_argument("--print", action="store_true", help="list the entities, open no viewer")
    vw.set_defaults(func=_lazy("deploy.launch.view", lambda m, a: m.view(a.run, a.print)))

    for role, (_, text) in ROLES.items():  # listed here, run by main() before any parsing
        sub.add_parser(role, help=text, add_help=False)

    fa = sub.add_parser(
        "faults",
        help="the network-fault suite: each fault against a baseline, pass/fail, recovery, cost",
        description="Flies a baseline and each fault scenario of deploy/faults/ and writes "
        "OUT/faults.md and OUT/faults.json. cloud_loss, cloud_burst, agent_partition, radio_loss, "
        "mocap and clock_offset fly in-process on a virtual clock, the rest as real processes; "
        "only a process-flown scenario that failed on a starved machine is made again. Exit "
        "status 1 if a scenario failed.",
    )
    fa.add_argument("--only", action="append", metavar="NAME", help="only this (repeatable)")
    fa.add_argument("--out", default="out/faults", help="output folder (default: out/faults)")
    fa.add_argument("--seed", type=int, default=18, help="seed of starts and links (18)")
    fa.add_argument("--doc", metavar="FILE", help="also write the table into FILE's markers")
    fa.add_argument(
        "--pauses",
        metavar="SHARE,MIN_S,MAX_S",
        help="emulate a starved machine: SIGSTOP each process with probability SHARE in "
        "spells of MIN_S-MAX_S s, e.g. 0.3,0.01,0.08 (also CIRCUMNAV_FAULT_PAUSES)",
    )
    fa.set_defaults(func=_lazy("deploy.faults", _faults))


def _bench_parsers(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    bench = sub.add_parser("bench", help="benchmarks (print figures and write JSON)")
    bsub = bench.add_subparsers(dest="bench_command", required=True, metavar="BENCH")
    bs = bsub.add_parser(
        "sim",
        help="simulator speed: the VII-A table time, events/s, scaling in N and T, and the "
        "whole `sim paper` process timed cold and warm",
    )
    bs.add_argument("--out", default="out/bench_sim.json", help="JSON output file")
    bs.add_argument("--repeats", type=int, default=5, help="repeats of the table (median; 5)")
    bs.add_argument("--quick", action="store_true", help="fewer repeats and sizes")
    bs.add_argument(
        "--baseline", metavar="CHECKOUT", help="also time `sim paper` of another checkout, in turn"
    )
    bs.set_defaults(func=_lazy("world.sim.bench", _bench_sim))
    br = bsub.add_parser(
        "runtime",
        help="distributed runtime: cloud access, pose-to-setpoint latency, CPU and memory of "
        "fleets of 5, 20 and 50 agent processes, Zenoh's latency controls side by side",
        description="Measures the machine's wake-up floor, the cloud in isolation, its capacity "
        "and transport floor, then per fleet size the fleet's floor and the fleet itself on "
        "each side of the A/B (docs/RUNTIME.md); prints a table, writes JSON.",
    )
    br.add_argument("--out", default="out/bench_runtime.json", help="JSON output file")
    br.add_argument("--sizes", help="fleet sizes, comma-separated (5,20,50; 3 with --quick)")
    br.add_argument("--duration", type=float, help="each fleet's flight [s] (20; 3 --quick)")
    br.add_argument(
        "--access-duration",
        type=float,
        help="seconds the smallest fleet flies at least, for its pooled access p99 (90; 0 "
        "with --quick)",
    )
    br.add_argument("--pairs", type=int, help="A/B rounds per fleet size (2; 1 with --quick)")
    br.add_argument(
        "--sides",
        help="the A/B's sides, comma-separated, the reference first, among qos, "
        "zenoh_default, express, qos_pools, insecure (auth off) (qos,zenoh_default,express; "
        "two with --quick)",
    )
    br.add_argument("--quick", action="store_true", help="every section once, small and short")
    br.set_defaults(func=_bench_runtime)
    bv = bsub.add_parser(
        "vehicles",
        help="D* held per vehicle model and setpoint mode: each vehicle's mean radius over the "
        "last 30 s and the convergence times, one fleet per row (docs/VEHICLES.md)",
        description="Flies one loopback fleet of 5 per row, one after the other: "
        "single_integrator, second_order, multicopter, multicopter+steady_wind and "
        "multicopter+wind (gusts), each under velocity setpoints and under position setpoints "
        "with velocity feed-forward, and `served` (the last vehicle a separate `circumnav "
        "vehicle` process, poses from its telemetry). Prints the table (with the gusts' floor: "
        "what the vehicles' own loop leaves) and writes JSON. Rows: --only "
        "multicopter/position_velocity, --only served, ... (all: about 35 min).",
    )
    bv.add_argument("--duration", type=float, default=150.0, help="each flight [s] (150)")
    bv.add_argument("--window", type=float, default=30.0, help="radius averaged over [s] (30)")
    bv.add_argument("--only", action="append", default=[], help="a row: MODEL[/MODE] or served")
    bv.add_argument("--out", default="out/bench_vehicles.json", help="JSON output file")
    bv.add_argument(
        "--virtual",
        action="store_true",
        help="fly on the virtual clock in this process (deploy/faults/virtual.py): a function of "
        "the config and its seeds, whatever the machine's load; no served rows",
    )
    _set_option(
        bv, "override a config key on every row, e.g. --set vehicles.wind.seed=11 (repeatable)"
    )
    bv.set_defaults(func=_lazy("deploy.bench.vehicles", _bench_vehicles))
    bb = bsub.add_parser(
        "baseline",
        help="this checkout's fleet against another checkout's (e.g. the previous main), "
        "alternated per fleet size: pose-to-setpoint p50 / p99 and cores, each with its ratio",
    )
    bb.add_argument("checkout", help="the other checkout (e.g. git worktree add ../before REV)")
    bb.add_argument("--sizes", default="5,20,50", help="fleet sizes (5,20,50)")
    bb.add_argument("--duration", type=float, default=20.0, help="each flight [s] (20)")
    bb.add_argument("--pairs", type=int, default=2, help="rounds per fleet size (2)")
    bb.add_argument(
        "--pose-hz", type=float, default=0.0, help="poses/s each agent takes (0: every frame)"
    )
    bb.add_argument("--out", default="out/bench_baseline.json", help="JSON output file")
    bb.set_defaults(func=_lazy("deploy.bench.baseline", _bench_baseline))


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="circumnav",
        description="Cloud-supported self-triggered multi-agent circumnavigation "
        "(Cavaliere, Mariniello, Adaldo et al.): exact simulator and distributed runtime.",
    )
    sub = ap.add_subparsers(dest="command", required=True, metavar="COMMAND")
    _sim_parsers(sub)
    _fleet_parsers(sub)
    _bench_parsers(sub)
    return ap


ROLES = {  # the module whose run(argv) is ``python -m`` of the role, and its line of help
    "cloud": ("cloud.__main__", "run the cloud repository alone (circumnav cloud --help)"),
    "world": ("world.__main__", "run the world / mocap emulator alone"),
    "radio": ("radio.__main__", "run one radio bridge alone"),
    "agent": ("agent.__main__", "run one agent alone"),
    "vehicle": ("world.vehicle_main", "emulated PX4-like vehicle(s) alone, PX4 SITL style"),
    "router": ("deploy.launch.router", "run the Zenoh router alone"),
}


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] in ROLES:  # a role alone: hand every option to its own parser
        import importlib

        return int(importlib.import_module(ROLES[argv[0]][0]).run(argv[1:]))
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args))
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # the reader went away (`circumnav sim run | head`): not an error
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())  # so the interpreter's final flush stays quiet
        return 0


if __name__ == "__main__":
    raise SystemExit(main())

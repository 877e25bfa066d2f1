"""The ``circumnav`` command: one entry point, a subcommand per job.

Subcommands import their work lazily so ``circumnav --help`` is instant and the simulator never
loads a transport.
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Sequence
from pathlib import Path


def _sim_paper(args: argparse.Namespace) -> int:
    from world.sim.paper import PaperSettings, print_report, run_paper

    st = PaperSettings(runs=args.runs, seed0=args.seed0, figure_seed=args.figure_seed)
    out = Path(args.out)
    result = run_paper(st, out, progress=not args.no_progress)
    print_report(result)
    print(
        f"\nwrote {out}/summary.json, runs.csv, fig2_beta_rule_a.png, fig3_beta_rule_b.png, "
        "fig4_planar_rule_b.png"
    )
    return 0


def _sim_run(args: argparse.Namespace) -> int:
    from world.sim.run import run_from_args

    return run_from_args(args)


def _sim_readings(args: argparse.Namespace) -> int:
    from world.sim.readings import main

    main(Path(args.out) if args.out else None, args.seed)
    return 0


def _sim_compare(args: argparse.Namespace) -> int:
    from world.sim.compare import Setting, main

    if args.lookahead < 0.0:
        raise SystemExit(f"error: --lookahead = {args.lookahead!r}: expected a number >= 0")
    st = Setting(
        "custom", n=args.n, horizon=args.horizon, download_age=args.download_age, runs=args.runs,
        lookahead=args.lookahead,
    )
    main(Path(args.out), args.suite, st, progress=not args.no_progress)
    return 0


def _sim_variants(args: argparse.Namespace) -> int:
    from world.sim.variants import main

    main()
    return 0


def _sim_startup(args: argparse.Namespace) -> int:
    from world.sim.startup import main

    main(args.runs)
    return 0


def _bench_sim(args: argparse.Namespace) -> int:
    from world.sim.bench import main

    main(Path(args.out), args.repeats, args.quick)
    return 0


def _up(args: argparse.Namespace) -> int:
    from deploy.base.config import ConfigError
    from deploy.base.session import config_from_args
    from deploy.launch.up import run_up

    cfg = config_from_args(args)  # a bad config exits with status 2, naming the key
    out = Path(args.out) if args.out else Path(cfg.run.out_dir)
    try:
        run_up(cfg, out, args.duration, progress=not args.quiet, recording=not args.no_recording)
    except ConfigError as exc:  # found at start-up (a vehicle that never answered)
        print(f"config error: {exc}", file=sys.stderr)
        return 2
    return 0


def _status(args: argparse.Namespace) -> int:
    from deploy.base.session import config_from_args
    from deploy.launch.status import collect, format_status

    cfg = config_from_args(args)
    secrets = Path(args.secrets) if args.secrets else None
    print(format_status(cfg, collect(cfg, args.timeout, secrets)))
    return 0


def _role(module: str):  # type: ignore[no-untyped-def]
    def run(args: argparse.Namespace) -> int:
        import importlib

        name = module if module.count(".") else f"{module}.__main__"
        main = importlib.import_module(name).run
        return int(main(args.rest))

    return run


def _bench_runtime(args: argparse.Namespace) -> int:
    from dataclasses import replace

    from deploy.bench.runtime import Plan, main

    sizes = None if args.sizes is None else tuple(int(n) for n in args.sizes.split(",") if n)
    sides = None if args.sides is None else tuple(v for v in args.sides.split(",") if v)
    plan = Plan.quick() if args.quick else Plan()
    given = {"sizes": sizes, "duration": args.duration, "pairs": args.pairs,
             "access_duration": args.access_duration, "variants": sides}
    main(Path(args.out), replace(plan, **{k: v for k, v in given.items() if v is not None}))
    return 0


def _faults(args: argparse.Namespace) -> int:
    from deploy.faults import main

    return main(Path(args.out), args.seed, args.only or (), Path(args.doc) if args.doc else None,
                args.pauses)


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="circumnav",
        description="Cloud-supported self-triggered multi-agent circumnavigation "
        "(Cavaliere, Mariniello, Adaldo et al.): exact simulator and distributed runtime.",
    )
    sub = ap.add_subparsers(dest="command", required=True, metavar="COMMAND")

    sim = sub.add_parser("sim", help="the exact event-driven simulator")
    simsub = sim.add_subparsers(dest="sim_command", required=True, metavar="SIMCOMMAND")
    sp = simsub.add_parser(
        "paper",
        help="reproduce Section VII: the Rule A / Rule B table, Figs. 2-4",
        description="Runs Section VII-A (100 paired random initial conditions on the circle, "
        "N=5, T=25 s, kappa=1, alpha=0.5, Rules A and B) and Section VII-B (N=5, kappa=0.2, "
        "alpha=0.4, Rule B, agents starting off the circle); prints the table next to the "
        "paper's values and writes summary.json, runs.csv and PNG figures.",
    )
    sp.add_argument("--out", default="out/paper", help="output folder (default: out/paper)")
    sp.add_argument("--runs", type=int, default=100, help="initial conditions per rule (100)")
    sp.add_argument("--seed0", type=int, default=0, help="first seed (0); seeds seed0..")
    sp.add_argument("--figure-seed", type=int, default=0, help="seed of Figs. 2-3 (0)")
    sp.add_argument("--no-progress", action="store_true", help="no progress bar")
    sp.set_defaults(func=_sim_paper)

    from world.sim.run import DESCRIPTION, add_run_arguments

    sr = simsub.add_parser(
        "run", help="simulate one scenario of a fleet config", description=DESCRIPTION
    )
    add_run_arguments(sr)
    sr.set_defaults(func=_sim_run)

    rd = simsub.add_parser(
        "readings",
        help="eq. (22) read literally vs as the error bound: Rule A's rate and intervals",
    )
    rd.add_argument("--seed", type=int, default=0, help="initial condition (0)")
    rd.add_argument("--out", help="JSON output file (optional)")
    rd.set_defaults(func=_sim_readings)

    cp = simsub.add_parser(
        "compare",
        help="Rules A, B and C on the same seeds: table, paired tests, Pareto plot",
        description="Runs the three cloud-access rules on the same seeded initial conditions "
        "(Section VII-A setting by default) and prints mean ± std and worst of t_c, accesses "
        "before t_c and the rate after, with paired t-tests; writes compare.json, runs.jsonl "
        "and pareto_*.png. --suite runs the robustness table of docs/RULES.md.",
    )
    cp.add_argument("--out", default="out/compare", help="output folder (default out/compare)")
    cp.add_argument(
        "--suite", action="store_true", help="base, 50 ms-old downloads, N = 10 and N = 20"
    )
    cp.add_argument("--n", type=int, default=5, help="agents (5)")
    cp.add_argument("--horizon", type=float, default=25.0, help="T [s] (25)")
    cp.add_argument("--download-age", type=float, default=0.0, help="age of downloads [s]")
    cp.add_argument("--runs", type=int, default=100, help="seeds (100)")
    cp.add_argument(
        "--lookahead",
        type=float,
        default=1.0,
        help="Rule C's lookahead ℓ, (C0) of docs/RULES.md (1; 0: Rule C holding β̂ as the "
        "paper's (8a) does); also applies to --suite",
    )
    cp.add_argument("--no-progress", action="store_true", help="no progress bar")
    cp.set_defaults(func=_sim_compare)

    va = simsub.add_parser(
        "variants", help="Rule A's table under the readings of (25) the paper leaves open"
    )
    va.set_defaults(func=_sim_variants)

    su = simsub.add_parser(
        "startup",
        help="Rule A's VII-A table under each start-up convention (the cloud at t = 0)",
        description="Runs Rule A (Section VII-A: N=5, kappa=1, alpha=0.5, T=25 s) on the same "
        "starts under each start-up convention (sim.t0 snapshot or sequential, "
        "sim.first_accesses in_turn or at_once, sim.t0_omega alpha or alpha_beta) and prints "
        "a Markdown table of t_c, accesses before t_c, the rate after t_c and how many runs "
        "end with 1, 2, 3 or 4 waves of accesses around the ring (docs/REPRODUCTION.md). "
        "The sequential conventions run on the reference simulator (about a minute).",
    )
    su.add_argument("--runs", type=int, default=100, help="starts, seeds 0.. (100)")
    su.set_defaults(func=_sim_startup)

    up = sub.add_parser(
        "up",
        help="start a whole fleet (router, cloud, world, radios, agents) and run it",
        description="Starts the router, the cloud, the world (emulated vehicles, mocap, "
        "bearing sensor), the radio bridges and one process per agent, waits for each to be "
        "ready, runs for the configured time (or until Ctrl-C), stops everything in order and "
        "leaves a run folder with logs, metrics.json, summary.png and recording.rrd.",
    )
    up.add_argument("config", nargs="?", help="fleet TOML (default: the embedded default fleet)")
    up.add_argument("--duration", type=float, help="seconds to run (default: run.duration_s)")
    up.add_argument("--out", help="parent folder of the run folder (default: run.out_dir)")
    up.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a config key, e.g. --set fleet.kappa=0.3 (repeatable)",
    )
    up.add_argument("--quiet", action="store_true", help="no live progress lines")
    up.add_argument("--no-recording", action="store_true", help="do not write a rerun recording")
    up.set_defaults(func=_up)

    st = sub.add_parser("status", help="the live cloud table (Table I) and the live processes")
    st.add_argument("config", nargs="?", help="fleet TOML (default: the embedded default)")
    st.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a config key (e.g. zenoh.router=tcp/127.0.0.1:7450)",
    )
    st.add_argument("--timeout", type=float, default=2.0, help="seconds to wait for answers")
    st.add_argument(
        "--secrets",
        help="the run's secrets folder, for a fleet with zenoh.auth/tls enabled (RUN_DIR/secrets)",
    )
    st.set_defaults(func=_status)

    for role, module, text in (
        ("cloud", "cloud", "run the cloud repository alone (circumnav cloud --help)"),
        ("world", "world", "run the world / mocap emulator alone"),
        ("radio", "radio", "run one radio bridge alone"),
        ("agent", "agent", "run one agent alone"),
        ("router", "deploy.launch.router", "run the Zenoh router alone"),
    ):
        rp = sub.add_parser(role, help=text, add_help=False)
        rp.add_argument("rest", nargs=argparse.REMAINDER, help="options of python -m " + module)
        rp.set_defaults(func=_role(module))

    fa = sub.add_parser(
        "faults",
        help="the network-fault suite: each fault on a real fleet, pass/fail, recovery, cost",
        description="Runs a baseline fleet and each fault scenario of deploy/faults/ (cloud "
        "loss and bursts, cloud and agent kills, partitions, radio loss and cuts, mocap gaps, "
        "clock offsets, bad configurations), prints the results table and writes "
        "OUT/faults.md and OUT/faults.json. A scenario that failed while the machine was "
        "starved (the world's loop late, or the hypervisor taking >= 10 % of the CPUs) is "
        "made again once it is quiet, at most twice; the row says so. Exit status 1 if a "
        "scenario failed.",
    )
    fa.add_argument("--only", action="append", metavar="NAME",
                    help="run only this scenario (repeatable); the baseline runs if needed")
    fa.add_argument("--out", default="out/faults", help="output folder (default: out/faults)")
    fa.add_argument("--seed", type=int, default=18, help="seed of starts and links (18)")
    fa.add_argument("--doc", metavar="FILE", help="also write the table into FILE (between "
                    "its faults-table markers), e.g. docs/FAULTS.md")
    fa.add_argument("--pauses", metavar="SHARE,MIN_S,MAX_S",
                    help="emulate a starved machine: during each mission, in spells of MIN_S-"
                    "MAX_S seconds, stop each of the fleet's processes with probability SHARE "
                    "(SIGSTOP), then let them run as long; e.g. 0.3,0.01,0.08 (default: off; "
                    "also the environment variable CIRCUMNAV_FAULT_PAUSES)")
    fa.set_defaults(func=_faults)

    bench = sub.add_parser("bench", help="benchmarks (print figures and write JSON)")
    bsub = bench.add_subparsers(dest="bench_command", required=True, metavar="BENCH")
    bs_help = "simulator speed: the VII-A table time, events/s, scaling in N and T"
    bs = bsub.add_parser("sim", help=bs_help, description=bs_help + " (prints, writes JSON)")
    bs.add_argument("--out", default="out/bench_sim.json",
                    help="JSON output file (default: out/bench_sim.json)")
    bs.add_argument("--repeats", type=int, default=5,
                    help="repeats of the table, the median is reported (default: 5)")
    bs.add_argument("--quick", action="store_true", help="fewer repeats and sizes")
    bs.set_defaults(func=_bench_sim)
    br_help = ("distributed runtime: cloud access round trip and throughput, pose-to-setpoint "
               "latency, CPU and memory per process with 5, 20 and 50 agent processes, each "
               "with zenoh.qos as configured, with Zenoh's defaults and with express on")
    br = bsub.add_parser(
        "runtime", help=br_help,
        description=br_help + ". First the machine's own wake-up latency, then the cloud in "
        "isolation (the agents' access channel on the cloud's direct link and through the "
        "router), its capacity (load processes each playing many agents at once) and the "
        "transport floor (the same clients against a bare Zenoh server answering constant "
        "replies in its callback); then, per fleet size, the fleet's floor (the pose -> "
        "command chain with bare echo agents) and the fleet itself on loopback, on each side "
        "of the A/B in turn: zenoh.qos as configured (priority interactive_high, poses "
        "dropped under congestion), Zenoh's defaults, and express on (with Zenoh's own "
        "thread pools, zenoh.runtime = pools); then the smallest fleet "
        "with the rerun recording on, the largest with its agents taking every other mocap "
        "frame, and the largest fleet's floor answering in Zenoh's callback and at 50 "
        "poses/s. Prints the figures and a table, writes JSON.",
    )
    br.add_argument("--out", default="out/bench_runtime.json",
                    help="JSON output file (default: out/bench_runtime.json)")
    br.add_argument("--sizes", default=None,
                    help="fleet sizes, comma-separated (default: 5,20,50; 3 with --quick)")
    br.add_argument("--duration", type=float, default=None,
                    help="seconds of flight of every fleet run (default: 20; 3 with --quick)")
    br.add_argument("--access-duration", type=float, default=None,
                    help="seconds the smallest fleet flies at least, so that its pooled "
                    "cloud accesses bound their p99 (>= 367 accesses; default: 90; 0 with "
                    "--quick)")
    br.add_argument("--pairs", type=int, default=None,
                    help="A/B rounds per fleet size, the sides alternated in each "
                    "(default: 2; 1 with --quick)")
    br.add_argument("--sides", default=None,
                    help="the sides of the A/B, comma-separated, the reference first: qos "
                    "(zenoh.qos as configured), zenoh_default (Zenoh's defaults), express "
                    "(as configured with express on, zenoh.runtime = pools), qos_pools (as "
                    "configured, zenoh.runtime = pools) (default: qos,zenoh_default,express; "
                    "qos,zenoh_default with --quick)")
    br.add_argument("--quick", action="store_true",
                    help="every section once, small and short (an end-to-end check, not a "
                    "measurement: well under a minute)")
    br.set_defaults(func=_bench_runtime)
    return ap


ROLES = {
    "cloud": "cloud",
    "world": "world",
    "radio": "radio",
    "agent": "agent",
    "router": "deploy.launch.router",
}


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] in ROLES:  # a role alone: hand every option to its own parser
        return _role(ROLES[argv[0]])(argparse.Namespace(rest=argv[1:]))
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

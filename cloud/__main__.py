"""``python -m cloud``: run the cloud repository of one fleet (argument parsing only)."""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path
from typing import Final, get_args, get_type_hints

from cloud import service
from deploy.base import zenoh_runtime
from deploy.base.config import QosSection
from deploy.base.security import CLOUD
from deploy.base.session import client_config, security_of

DESCRIPTION = """\
Serve Table I of the paper (one row per agent: tau, phi_hat, omega, tau_next) for the fleet
under circumnav/<fleet>, persisted in a SQLite file (WAL; see --durability).

The agents' access channel, their one protocol with the cloud: a RowRequest (read a row) or a
RowUpload (write the own row) published on circumnav/<fleet>/cloud/req/<i> is answered on
circumnav/<fleet>/cloud/rep/<i> by a CloudReply with the request's number: the row or NoRow,
or the WriteAck ("the newest tau wins") once the row is on disk. Agent i reads only its own
row and its neighbour's (i mod N + 1) and writes only its own. With --access-listen the
channel is served on a direct link: the cloud also listens there (as a Zenoh router of its
own) and the agents connect to it, one router hop less. With --secrets as well, that link
accepts only the agents' credentials (a tls/ ENDPOINT: with the link's own certificate) and
lets agent i publish only cloud/req/<i> and hear only cloud/rep/<i>. The reply publishers use
Zenoh's express flag and --qos-priority (zenoh.qos in a deployment's TOML).

For observers (circumnav status, tools): get circumnav/<fleet>/cloud/row/<i> (or row/*)
returns the stored rows, or NoRow for an agent that has not written yet; nothing writes there.

The process runs as a Zenoh client of the router at --connect (multicast scouting off),
declares the liveliness token circumnav/<fleet>/alive/cloud/main, publishes its counters on
circumnav/<fleet>/metrics/cloud/main every --metrics-period seconds, and stops cleanly on
SIGINT or SIGTERM. On start it serves every row committed to --db by an earlier run.
"""

PRIORITIES: Final = get_args(get_type_hints(QosSection)["priority"])


def parse_args(argv: Sequence[str] | None = None) -> argparse.Namespace:
    """Parse the command line of ``python -m cloud``."""
    parser = argparse.ArgumentParser(
        prog="python -m cloud",
        description=DESCRIPTION,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--fleet", required=True, help="fleet name (key prefix circumnav/NAME)")
    parser.add_argument("--n", type=int, required=True, help="number of agents N (rows 1..N)")
    parser.add_argument("--db", type=Path, required=True, help="SQLite file of the repository")
    parser.add_argument(
        "--connect",
        action="append",
        metavar="ENDPOINT",
        help="Zenoh router endpoint, repeatable (default tcp/127.0.0.1:7447)",
    )
    parser.add_argument(
        "--access-listen",
        action="append",
        metavar="ENDPOINT",
        help="serve the agents' access channel on a direct link listening here, repeatable "
        "(cloud.listen; default: through the router)",
    )
    default = QosSection()
    parser.add_argument(
        "--qos-express",
        action=argparse.BooleanOptionalAction,
        default=default.express,
        help="send each reply at once, unbatched (zenoh.qos.express; default on)",
    )
    parser.add_argument(
        "--qos-priority",
        choices=PRIORITIES,
        default=default.priority,
        help=f"Zenoh priority of the replies (zenoh.qos.priority; default {default.priority})",
    )
    parser.add_argument(
        "--ready-file",
        type=Path,
        help="file written once serving (JSON with pid), removed on a clean exit",
    )
    parser.add_argument(
        "--metrics-period", type=float, default=1.0, help="seconds between metrics (default 1)"
    )
    parser.add_argument(
        "--open-timeout",
        type=float,
        default=10.0,
        help="seconds to keep retrying to reach the router (default 10)",
    )
    parser.add_argument(
        "--durability",
        choices=["process", "power"],
        default="process",
        help="process: an acknowledged row survives a SIGKILL of the cloud (WAL, "
        "synchronous=NORMAL; default); power: also a power cut (fsync per write)",
    )
    parser.add_argument(  # security: see deploy/base/security.py
        "--secrets",
        type=Path,
        metavar="DIR",
        help="the deployment's credentials folder; log in as identity 'cloud' (and secure "
        "the --access-listen link with it)",
    )
    parser.add_argument(
        "--run-dir",
        type=Path,
        help="write metrics/cloud.json (and the rerun "
        "part with --recording-id) in this run folder at exit",
    )
    parser.add_argument("--recording-id", help="rerun recording id shared by the run")
    zenoh_runtime.add_argument(parser)
    parser.add_argument(
        "--epoch",
        type=float,
        help="wall-clock time [s since 1970] of the mission's t = 0: rows of another mission "
        "found in --db are moved to its rows_archive table before serving (a restart within "
        "the mission keeps its rows); default: no check",
    )
    args = parser.parse_args(argv)
    if args.n < 1:
        parser.error(f"--n must be >= 1, got {args.n}")
    if args.metrics_period <= 0:
        parser.error(f"--metrics-period must be > 0, got {args.metrics_period}")
    return args


def run(argv: Sequence[str] | None = None) -> int:
    """Entry point: parse ``argv`` and serve."""
    args = parse_args(argv)
    zenoh_runtime.select(args.zenoh_runtime)  # before the first session
    settings = service.Settings(
        fleet=args.fleet,
        n=args.n,
        db=args.db,
        ready_file=args.ready_file,
        metrics_period=args.metrics_period,
        open_timeout=args.open_timeout,
        durability=args.durability,
        run_dir=args.run_dir,
        recording_id=args.recording_id,
        access_listen=tuple(args.access_listen or ()),
        mission=args.epoch,
        secrets=args.secrets,
        qos=QosSection(express=args.qos_express, priority=args.qos_priority),
    )
    conf = client_config(args.connect or ["tcp/127.0.0.1:7447"], security_of(args, CLOUD))
    return service.main(conf, settings)


if __name__ == "__main__":
    raise SystemExit(run())

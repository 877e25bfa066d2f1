"""``python -m cloud``: run the cloud repository of one fleet (argument parsing only)."""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path

from cloud import service
from deploy.base import zenoh_runtime
from deploy.base.security import CLOUD
from deploy.base.session import client_config, security_of

DESCRIPTION = """\
Serve Table I of the paper (one row per agent: tau, phi_hat, omega, tau_next) as a Zenoh
storage under circumnav/<fleet>, persisted in a SQLite file (WAL; see --durability).

Keys: get circumnav/<fleet>/cloud/row/<i> (or row/*) returns the stored rows, or NoRow for an
agent that has not written yet; get circumnav/<fleet>/cloud/write/<i> with an encoded row as
payload stores it ("the newest tau wins") and replies a WriteAck once the row is on disk; a
put on cloud/row/<i> is an unacknowledged write. The process runs as a Zenoh client of the
router at --connect (multicast scouting off), declares the liveliness token
circumnav/<fleet>/alive/cloud/main, publishes its counters on
circumnav/<fleet>/metrics/cloud/main every --metrics-period seconds, and stops cleanly on
SIGINT or SIGTERM. On start it serves every row committed to --db by an earlier run.

The agents' access channel: a RowRequest or RowUpload published on
circumnav/<fleet>/cloud/req/<i> is answered on circumnav/<fleet>/cloud/rep/<i> (same rules, same
store). With --access-listen the channel is served on a direct link: the cloud also listens
there (as a Zenoh router of its own) and the agents connect to it, one router hop less. With
--secrets as well, that link accepts only the agents' credentials (a tls/ ENDPOINT: with the
link's own certificate) and lets agent i publish only cloud/req/<i> and hear only
cloud/rep/<i>.

With --fast-host (the fast path, fastpath.enabled and fastpath.cloud in a deployment's TOML)
the channel is also served as UDP datagrams on a port bound on that host and published on
circumnav/<fleet>/fast/cloud: each datagram a FastRequest (the asker and its RowRequest or
RowUpload), answered by a CloudReply datagram to its source. Datagrams are not authenticated.
"""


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
    parser.add_argument(
        "--fast-host",
        metavar="HOST",
        help="also serve the access channel as UDP datagrams on a port bound on HOST and "
        "advertised on circumnav/<fleet>/fast/cloud (fastpath.cloud; default: Zenoh only)",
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
    if args.fast_host is not None and args.secrets is not None:
        parser.error("--fast-host with --secrets: the fast path's datagrams are not "
                     "authenticated (docs/SECURITY.md)")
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
        fast_host=args.fast_host,
    )
    conf = client_config(args.connect or ["tcp/127.0.0.1:7447"], security_of(args, CLOUD))
    return service.main(conf, settings)


if __name__ == "__main__":
    raise SystemExit(run())

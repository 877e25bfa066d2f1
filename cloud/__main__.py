"""``python -m cloud``: run the cloud repository of one fleet (argument parsing only)."""

from __future__ import annotations

import argparse
import math
from collections.abc import Sequence
from dataclasses import fields
from pathlib import Path
from typing import Final, get_args, get_type_hints

from cloud import service
from deploy.base import orphan, zenoh_runtime
from deploy.base.config import QosSection
from deploy.base.security import CLOUD
from deploy.base.session import client_config, security_of

DESCRIPTION = """\
Serve Table I of the paper (one row per agent: tau, phi_hat, omega, tau_next) for the fleet
under circumnav/<fleet>, persisted in a SQLite file (WAL; see --durability).

Agents: a RowRequest or RowUpload on circumnav/<fleet>/cloud/req/<i> is answered on
cloud/rep/<i> by a CloudReply (the row or NoRow, or the WriteAck once the row is on disk);
agent i reads rows i and i mod N + 1 and writes only row i. Observers: get cloud/row/<i>.
The process publishes its counters on metrics/cloud/main and stops cleanly on SIGINT or
SIGTERM; on start it serves every row committed to --db by an earlier run.
"""

PRIORITIES: Final = get_args(get_type_hints(QosSection)["priority"])


def parse_args(argv: Sequence[str] | None = None) -> argparse.Namespace:
    """Parse the command line of ``python -m cloud``."""
    parser = argparse.ArgumentParser(
        prog="python -m cloud",
        description=DESCRIPTION,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    add, qos = parser.add_argument, QosSection()
    add("--fleet", required=True, help="fleet name (key prefix circumnav/NAME)")
    add("--n", type=int, required=True, help="number of agents N (rows 1..N)")
    add("--db", type=Path, required=True, help="SQLite file of the repository")
    router = "Zenoh router, repeatable (default tcp/127.0.0.1:7447)"
    add("--connect", action="append", metavar="ENDPOINT", help=router)
    access = "serve the agents' access channel on a direct link listening here, repeatable "
    access += "(cloud.listen; default: through the router)"
    add("--access-listen", action="append", metavar="ENDPOINT", help=access)
    express = "send each reply at once, unbatched (zenoh.qos.express)"
    add("--qos-express", action=argparse.BooleanOptionalAction, default=qos.express, help=express)
    priority = "Zenoh priority of the replies (zenoh.qos.priority)"
    add("--qos-priority", choices=PRIORITIES, default=qos.priority, help=priority)
    ready = "file written once serving (JSON with pid), removed at exit"
    add("--ready-file", type=Path, help=ready)
    add("--metrics-period", type=float, default=1.0, help="seconds between metrics (default 1)")
    add("--open-timeout", type=float, default=10.0, help="seconds to reach the router (default 10)")
    durability = "process: an acknowledged row survives a SIGKILL of the cloud (WAL, "
    durability += "synchronous=NORMAL; default); power: also a power cut (fsync per write)"
    add("--durability", choices=["process", "power"], default="process", help=durability)
    secrets = "the deployment's credentials folder; log in as identity 'cloud' (and secure the "
    secrets += "--access-listen link with it)"
    add("--secrets", type=Path, metavar="DIR", help=secrets)  # deploy/base/security.py
    add("--run-dir", type=Path, help="write metrics/cloud.json (and the rerun part) here at exit")
    add("--recording-id", help="rerun recording id shared by the run")
    zenoh_runtime.add_argument(parser)
    epoch = "wall-clock time [s since 1970] of the mission's t = 0: rows of another mission "
    epoch += "found in --db are moved to its rows_archive table before serving; default: no check"
    add("--epoch", type=float, help=epoch)
    skew = "refuse rows whose tau is this far [s] ahead of the mission clock (needs --epoch)"
    add("--max-skew-s", type=float, default=math.inf, help=skew)
    omega = "refuse rows whose omega is outside [0, this] [rad/s]: kappa (alpha + 2 pi)"
    add("--omega-max", type=float, default=math.inf, help=omega)
    grace = "take an agent whose liveliness token is gone this long [s] off the ring, and let it "
    grace += "in again when it is back (membership.grace_s); the ring is published on circumnav/"
    grace += "<fleet>/ring and carried in every reply; default: the paper's fixed ring of all N"
    add("--membership-grace-s", type=float, metavar="S", help=grace)
    args = parser.parse_args(argv)
    if args.membership_grace_s is not None and not args.membership_grace_s > 0:
        parser.error(f"--membership-grace-s must be > 0, got {args.membership_grace_s}")
    if args.n < 1:
        parser.error(f"--n must be >= 1, got {args.n}")
    if args.metrics_period <= 0:
        parser.error(f"--metrics-period must be > 0, got {args.metrics_period}")
    return args


def run(argv: Sequence[str] | None = None) -> int:
    """Entry point: parse ``argv`` and serve."""
    args = parse_args(argv)
    zenoh_runtime.select(args.zenoh_runtime)  # before the first session
    known = vars(args)  # the options named like a setting, then the others
    same = {f.name: known[f.name] for f in fields(service.Settings) if f.name in known}
    settings = service.Settings(
        **{**same, "access_listen": tuple(args.access_listen or ())},
        mission=args.epoch,
        qos=QosSection(express=args.qos_express, priority=args.qos_priority),
    )
    conf = client_config(args.connect or ["tcp/127.0.0.1:7447"], security_of(args, CLOUD))
    return service.main(conf, settings)


if __name__ == "__main__":
    orphan.die_with_launcher()  # first: a launcher that dies takes this process along
    raise SystemExit(run())

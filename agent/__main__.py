"""``python -m agent --id I``: run agent I of a deployment (argument parsing only)."""

from __future__ import annotations

import argparse
from collections.abc import Sequence

from deploy.base import orphan
from deploy.base.config import DeployConfig
from deploy.base.security import agent_identity
from deploy.base.session import (
    add_common_args,
    client_config,
    config_from_args,
    connect_of,
    security_of,
)

DESCRIPTION = """\
Run one agent of the fleet: the paper's controller (agent/core) in a thin Zenoh shell. It
measures bearings when trigger (13) fires, accesses the cloud when its rule says so (over a
direct link at cloud.listen or --cloud-connect, else through the router) and streams velocity
commands (8b) to its radio bridge. On SIGINT/SIGTERM it writes <run-dir>/metrics/agent-I.json.
"""


def parse_args(argv: Sequence[str] | None = None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(
        prog="python -m agent",
        description=DESCRIPTION,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    add = ap.add_argument
    add("--id", type=int, required=True, help="agent index i (1..N)")
    offset = "add this many seconds to this agent's clock (fault tests)"
    add("--clock-offset", type=float, default=0.0, help=offset)
    cloud = "the cloud's direct link for the access channel, repeatable (default: cloud.listen "
    cloud += 'of the config; "": through the router)'
    add("--cloud-connect", action="append", metavar="ENDPOINT", help=cloud)
    add_common_args(ap)
    return ap.parse_args(argv)


def run(argv: Sequence[str] | None = None) -> int:
    from agent.process import main, settings_from_args

    args = parse_args(argv)
    cfg = config_from_args(args)
    if not 1 <= args.id <= cfg.fleet.n:
        raise SystemExit(f"error: --id = {args.id}: expected an agent id in 1..{cfg.fleet.n}")
    security = security_of(args, agent_identity(args.id))
    conf = client_config(connect_of(args, cfg), security)
    return main(conf, cfg, settings_from_args(args), cloud_of(args, cfg), security)


def cloud_of(args: argparse.Namespace, cfg: DeployConfig) -> list[str]:
    """Endpoints of the direct link to the cloud ([] for none: through the router)."""
    if args.cloud_connect:
        return [e for e in args.cloud_connect if e]
    return [cfg.cloud_direct] if cfg.cloud_direct else []


if __name__ == "__main__":
    orphan.die_with_launcher()  # first: a launcher that dies takes this process along
    raise SystemExit(run())

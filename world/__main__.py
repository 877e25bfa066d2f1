"""``python -m world``: the physical world and the lab around it (argument parsing only)."""

from __future__ import annotations

import argparse
from collections.abc import Sequence

from deploy.base import orphan
from deploy.base.security import WORLD
from deploy.base.session import (
    add_common_args,
    client_config,
    config_from_args,
    connect_of,
    security_of,
)

DESCRIPTION = """\
Emulate the lab of a deployment: one PX4-like MAVLink 2 vehicle per agent not in
vehicles.real (UDP 127.0.0.1:vehicles.port(i), system id i) stepped at rates.world_hz, the
motion-capture system publishing their poses at rates.mocap_hz, and the bearing sensor (eq. (6)
of the paper), with [sensors] noise and [links.mocap] / [links.bearing] impairments.  Stops
cleanly on SIGINT or SIGTERM and then writes <run-dir>/metrics/world.json.
"""


def parse_args(argv: Sequence[str] | None = None) -> argparse.Namespace:
    """Parse the command line of ``python -m world``."""
    ap = argparse.ArgumentParser(
        prog="python -m world",
        description=DESCRIPTION,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    add_common_args(ap)
    return ap.parse_args(argv)


def run(argv: Sequence[str] | None = None) -> int:
    """Entry point: parse ``argv`` and run the world."""
    from world.process import main, settings_from_args

    args = parse_args(argv)
    cfg = config_from_args(args)
    conf = client_config(connect_of(args, cfg), security_of(args, WORLD))
    return main(conf, cfg, settings_from_args(args))


if __name__ == "__main__":
    orphan.die_with_launcher()  # first: a launcher that dies takes this process along
    raise SystemExit(run())

"""``python -m radio --name NAME``: run one radio bridge (argument parsing only)."""

from __future__ import annotations

import argparse
import logging
import sys
import time
from collections.abc import Sequence

from deploy.base import orphan
from deploy.base.security import radio_identity
from deploy.base.session import (
    add_common_args,
    client_config,
    config_from_args,
    connect_of,
    security_of,
)
from radio.bridge import Settings, main
from radio.watchdog import WatchdogParams

DESCRIPTION = """\
Bridge the velocity commands of the agents served by radio NAME ([[radios]] of the config;
default: one radio "radio0" serving every agent) to their MAVLink vehicles (emulated vehicle i
on UDP 127.0.0.1:vehicles.port(i), system id i, or the vehicles.real URI), put in OFFBOARD and
armed at start.  A command older than --stale-after seconds becomes a zero-velocity hold; after
--stop-after seconds the stream stops and the vehicle's own failsafe lands it.  Publishes each
vehicle's status and the bridge's metrics; SIGINT / SIGTERM land every vehicle and exit 0.
"""


_SECONDS_OPTIONS = (
    ("--stale-after", 0.3, "command age [s] at which the bridge holds (default 0.3)"),
    ("--stop-after", 2.0, "command age [s] at which the bridge stops streaming (default 2.0)"),
    (
        "--startup-timeout",
        10.0,
        "seconds for the vehicles' OFFBOARD start-up before the ready file is written with the "
        "failures listed, or the bridge exits 1 if none came up (default 10)",
    ),
    ("--open-timeout", 10.0, "seconds to keep retrying to reach the Zenoh router (default 10)"),
)
"""Options in seconds, each > 0: (flag, default, help)."""


def parse_args(argv: Sequence[str] | None = None) -> argparse.Namespace:
    """Parse the command line of ``python -m radio``."""
    parser = argparse.ArgumentParser(
        prog="python -m radio",
        description=DESCRIPTION,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--name", required=True, help="radio name ([[radios]] entry)")
    add_common_args(parser)
    for flag, default, text in _SECONDS_OPTIONS:
        parser.add_argument(flag, type=float, default=default, metavar="S", help=text)
    args = parser.parse_args(argv)
    for flag, _, _ in _SECONDS_OPTIONS:
        if not getattr(args, flag[2:].replace("-", "_")) > 0:
            parser.error(f"{flag} must be > 0")
    if args.stop_after < args.stale_after:
        parser.error("--stop-after must be >= --stale-after")
    return args


def run(argv: Sequence[str] | None = None) -> int:
    """Entry point: parse ``argv``, pick the radio, serve."""
    args = parse_args(argv)
    cfg = config_from_args(args)
    settings = Settings(
        cfg=cfg,
        name=args.name,
        epoch=args.epoch if args.epoch is not None else time.time(),
        run_dir=args.run_dir,
        ready_file=args.ready_file,
        recording_id=args.recording_id,
        watchdog=WatchdogParams(args.stale_after, args.stop_after),
        startup_timeout_s=args.startup_timeout,
        open_timeout_s=args.open_timeout,
    )
    try:
        radio = settings.radio
    except KeyError as exc:  # it names the radio and lists the config's
        print(f"python -m radio: {exc.args[0]}", file=sys.stderr)
        return 2
    logging.basicConfig(
        level=logging.INFO,
        format=f"%(asctime)s radio-{radio.name} %(levelname)s %(message)s",
        stream=sys.stderr,
    )
    conf = client_config(connect_of(args, cfg), security_of(args, radio_identity(args.name)))
    return main(conf, settings)


if __name__ == "__main__":
    orphan.die_with_launcher()  # first: a launcher that dies takes this process along
    raise SystemExit(run())

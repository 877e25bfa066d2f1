"""``python -m deploy.launch.router``: the Zenoh router every circumnav process connects to,
in router mode with multicast scouting off (processes find it through ``--connect`` only)."""

from __future__ import annotations

import argparse
import sys
import threading
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import zenoh

from deploy.base import orphan, zenoh_runtime
from deploy.base.session import on_stop_signals, router_config, write_ready

if TYPE_CHECKING:
    from deploy.base.config import DeployConfig


def pose_throttles(cfg: DeployConfig) -> list[tuple[str, float]]:
    """(key, most messages per second) for each agent's pose key when the agents take every
    k-th mocap frame (``rates.agent_pose_hz``): mocap_hz / (k - 1/2), so that a frame up to
    half a period late or early still leaves every k-th one passing; none for k = 1."""
    from deploy.base import wire

    k = cfg.rates.pose_every
    if k == 1:
        return []
    hz = cfg.rates.mocap_hz / (k - 0.5)
    return [(wire.pose_key(cfg.key_prefix, i), hz) for i in range(1, cfg.fleet.n + 1)]


def main(conf: zenoh.Config, ready_file: Path | None = None) -> int:
    """Route until SIGINT or SIGTERM; returns the exit status."""
    zenoh.init_log_from_env_or("error")
    if ready_file is not None:
        ready_file.unlink(missing_ok=True)
    stop = threading.Event()
    restore_signals = on_stop_signals(stop.set)
    try:
        with zenoh.open(conf) as session:
            write_ready(ready_file, {"zid": str(session.zid())})
            while not stop.wait(1.0):
                pass
    finally:
        restore_signals()
        if ready_file is not None:
            ready_file.unlink(missing_ok=True)
    return 0


def _throttle(text: str) -> tuple[str, float]:
    key, sep, hz = text.rpartition("=")
    try:
        rate = float(hz)
    except ValueError:
        rate = -1.0
    if not sep or not key or not rate > 0:
        raise argparse.ArgumentTypeError(
            f"{text!r}: expected KEY=HZ with a key expression and a rate > 0, "
            "e.g. circumnav/default/mocap/pose/1=66.7"
        )
    return key, rate


def parse_args(argv: Sequence[str] | None = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(
        prog="python -m deploy.launch.router",
        description="Run the Zenoh router of a circumnav deployment (multicast scouting off).",
    )
    add = parser.add_argument
    add(
        "--listen",
        action="append",
        metavar="ENDPOINT",
        help="repeatable (default tcp/127.0.0.1:7447)",
    )
    add("--ready-file", type=Path, help="written once listening, removed on a clean exit")
    add(
        "--throttle",
        action="append",
        type=_throttle,
        default=[],
        metavar="KEY=HZ",
        help="at most HZ puts per second on KEY to each subscriber (repeatable)",
    )
    add("--config", type=Path, metavar="FLEET_TOML", help="add its rates.agent_pose_hz throttles")
    zenoh_runtime.add_argument(parser)
    add("--secrets", type=Path, metavar="DIR", help="credentials folder (auth, TLS, ACL)")
    return parser.parse_args(argv)


def run(argv: Sequence[str] | None = None) -> int:
    args = parse_args(argv)
    zenoh_runtime.select(args.zenoh_runtime)  # before the first session
    throttles = list(args.throttle)
    if args.config is not None:
        from deploy.base.config import ConfigError, load_config

        try:
            throttles += pose_throttles(load_config(args.config))
        except (ConfigError, OSError) as exc:
            print(f"config error: {exc}", file=sys.stderr)
            return 2
    conf = router_config(args.listen or ["tcp/127.0.0.1:7447"], args.secrets, throttles)
    return main(conf, args.ready_file)


if __name__ == "__main__":
    orphan.die_with_launcher()  # first: a launcher that dies takes this process along
    raise SystemExit(run())

"""``python -m deploy.launch.router``: the Zenoh router every circumnav process connects to.

A zenoh-python session in router mode listening on the given endpoints, with multicast
scouting off (processes find it through their ``--connect`` endpoint only). It writes the
ready file once listening and runs until SIGINT or SIGTERM.
"""

from __future__ import annotations

import argparse
import json
import os
import queue
import signal
import sys
from collections.abc import Sequence
from pathlib import Path
from types import FrameType
from typing import TYPE_CHECKING

import zenoh

from deploy.base import zenoh_runtime

if TYPE_CHECKING:
    from deploy.base.config import DeployConfig


def pose_throttles(cfg: DeployConfig) -> list[tuple[str, float]]:
    """(key, most messages per second) for each agent's pose key when the agents take every
    k-th mocap frame (``rates.agent_pose_hz``); none when they take every frame.  The limit
    sits halfway between k and k - 1 frame periods, (k - 1/2) / mocap_hz, so that a frame
    late or early by up to half a period still leaves every k-th one passing."""
    from deploy.base import wire

    k = cfg.rates.pose_every
    if k == 1:
        return []
    hz = cfg.rates.mocap_hz / (k - 0.5)
    return [(wire.pose_key(cfg.key_prefix, i), hz) for i in range(1, cfg.fleet.n + 1)]


def router_config(
    listen: Sequence[str],
    secrets: Path | None = None,
    throttles: Sequence[tuple[str, float]] = (),
) -> zenoh.Config:
    """Zenoh router configuration listening on ``listen``, multicast scouting off; with
    ``secrets`` (a credentials folder, :mod:`deploy.base.security`) also its usrpwd dictionary,
    TLS certificate and access-control rules; with ``throttles`` ((key, hz) pairs) Zenoh's
    downsampling on the router's egress: at most hz puts per second on each key (one rule
    per key: a rule throttles everything it matches together)."""
    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps("router"))
    conf.insert_json5("listen/endpoints", json.dumps(list(listen)))
    conf.insert_json5("scouting/multicast/enabled", json.dumps(False))
    if throttles:
        rules = [{"key_expr": key, "freq": hz} for key, hz in throttles]
        downsampling = [{"flows": ["egress"], "messages": ["put"], "rules": rules}]
        conf.insert_json5("downsampling", json.dumps(downsampling))
    if secrets is not None:  # security: the inserts deploy.base.security.make_credentials wrote
        from deploy.base.security import load_router_extras

        for key, value in load_router_extras(secrets).items():
            conf.insert_json5(key, json.dumps(value))
    return conf


def main(conf: zenoh.Config, ready_file: Path | None = None) -> int:
    """Route until SIGINT or SIGTERM; returns the exit status."""
    zenoh.init_log_from_env_or("error")
    if ready_file is not None:
        ready_file.unlink(missing_ok=True)
    stop: queue.SimpleQueue[int] = queue.SimpleQueue()

    def on_signal(signum: int, frame: FrameType | None) -> None:
        stop.put(signum)

    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        with zenoh.open(conf) as session:
            if ready_file is not None:
                info = {"pid": os.getpid(), "zid": str(session.zid())}
                tmp = ready_file.with_name(ready_file.name + ".tmp")
                tmp.write_text(json.dumps(info))
                os.replace(tmp, ready_file)
            while True:
                try:
                    stop.get(timeout=1.0)
                    break
                except queue.Empty:
                    continue
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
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
    """Parse the command line of ``python -m deploy.launch.router``."""
    parser = argparse.ArgumentParser(
        prog="python -m deploy.launch.router",
        description="Run the Zenoh router of a circumnav deployment (multicast scouting off).",
    )
    parser.add_argument(
        "--listen",
        action="append",
        metavar="ENDPOINT",
        help="endpoint to listen on, repeatable (default tcp/127.0.0.1:7447)",
    )
    parser.add_argument(
        "--ready-file", type=Path, help="file written once listening, removed on a clean exit"
    )
    parser.add_argument(
        "--throttle",
        action="append",
        type=_throttle,
        default=[],
        metavar="KEY=HZ",
        help="at most HZ puts per second on KEY to each subscriber (Zenoh downsampling on the "
        "router's egress), repeatable; circumnav up passes one per agent's pose key when "
        "rates.agent_pose_hz asks the agents to take every k-th mocap frame",
    )
    parser.add_argument(
        "--config",
        type=Path,
        metavar="FLEET_TOML",
        help="the deployment's config: adds the throttles its rates.agent_pose_hz asks for "
        "(one per agent's pose key), as circumnav up does; the router needs nothing else "
        "from it",
    )
    zenoh_runtime.add_argument(parser)
    parser.add_argument(  # security: see deploy/base/security.py
        "--secrets",
        type=Path,
        metavar="DIR",
        help="the deployment's credentials folder: authentication, TLS and access control",
    )
    return parser.parse_args(argv)


def run(argv: Sequence[str] | None = None) -> int:
    """Entry point: parse ``argv`` and route."""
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
    raise SystemExit(run())

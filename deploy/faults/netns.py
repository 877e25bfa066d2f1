"""A real partition: a network namespace joined to the host by a veth pair, and a fleet whose
one agent runs inside it (``python -m deploy.faults netns-exec NS MODULE ARGS...``)."""

from __future__ import annotations

import contextlib
import os
import shutil
import socket
import subprocess
import sys
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from typing import Any

from deploy.launch.up import Fleet


class NetnsError(RuntimeError):
    """A network-namespace step failed (the message names the command and its stderr)."""


@dataclass(frozen=True, slots=True)
class Netns:
    """Namespace ``name``: ``host_ip`` on ``host_dev`` in the host, ``ns_ip`` on ``ns_dev``
    inside (a /30)."""

    name: str
    host_dev: str
    ns_dev: str
    host_ip: str
    ns_ip: str


def _ip(*args: str) -> None:
    try:
        r = subprocess.run(["ip", *args], capture_output=True, text=True, timeout=10)
    except (OSError, subprocess.TimeoutExpired) as exc:
        raise NetnsError(f"ip {' '.join(args)}: {exc}") from None
    if r.returncode != 0:
        raise NetnsError(f"ip {' '.join(args)}: {r.stderr.strip() or r.returncode}")


def _free_subnet() -> int:
    """c of a 10.213.c.0/30 no interface of the host uses."""
    cmd = ["ip", "-o", "-4", "addr"]
    used = subprocess.run(cmd, capture_output=True, text=True, timeout=10).stdout
    for c in range(os.getpid() % 200, os.getpid() % 200 + 256):
        if f"10.213.{c % 256}." not in used:
            return c % 256
    raise NetnsError("no free 10.213.c.0/30 subnet")


@contextlib.contextmanager
def veth_namespace() -> Iterator[Netns]:
    """Create a namespace and a veth pair with addresses; always delete both on the way out."""
    c = _free_subnet()
    tag = f"{os.getpid() % 100000}{c % 10}"
    ns = Netns(f"cnv{tag}", f"cnvh{tag}", f"cnvn{tag}", f"10.213.{c}.1", f"10.213.{c}.2")
    with contextlib.ExitStack() as stack:
        _ip("netns", "add", ns.name)
        stack.callback(_ip, "netns", "del", ns.name)
        _ip("link", "add", ns.host_dev, "type", "veth", "peer", "name", ns.ns_dev, "netns", ns.name)
        stack.callback(_ip, "link", "del", ns.host_dev)
        _ip("addr", "add", f"{ns.host_ip}/30", "dev", ns.host_dev)
        _ip("link", "set", ns.host_dev, "up")
        _ip("-n", ns.name, "addr", "add", f"{ns.ns_ip}/30", "dev", ns.ns_dev)
        _ip("-n", ns.name, "link", "set", ns.ns_dev, "up")
        _ip("-n", ns.name, "link", "set", "lo", "up")
        yield ns


def set_link(ns: Netns, up: bool) -> None:
    """Take the namespace's end of the veth down (a cable pulled) or up again."""
    _ip("-n", ns.name, "link", "set", ns.ns_dev, "up" if up else "down")


def netns_capability() -> str | None:
    """None if a process in its own namespace reaches a TCP server of the host through a veth
    here (tried for real); otherwise why not."""
    if not sys.platform.startswith("linux") or shutil.which("ip") is None:
        return "needs Linux with iproute2 (`ip`)"
    probe = "import socket,sys; socket.create_connection((sys.argv[1], int(sys.argv[2])), 3)"
    try:
        with veth_namespace() as ns, socket.socket() as srv:
            srv.bind((ns.host_ip, 0))
            srv.listen()
            cmd = ["ip", "netns", "exec", ns.name, sys.executable, "-c", probe, ns.host_ip]
            cmd.append(str(srv.getsockname()[1]))
            r = subprocess.run(cmd, capture_output=True, text=True, timeout=20)
            if r.returncode != 0:
                return f"no TCP through the veth: {r.stderr.strip()[-200:]}"
    except (NetnsError, OSError, subprocess.TimeoutExpired) as exc:
        return f"cannot create a network namespace with a veth pair: {exc}"
    return None


class NetnsFleet(Fleet):
    """A fleet whose router (and the cloud's direct link, if any) also listens on the veth's
    host address, on ports free now, and whose agent ``agent`` runs inside ``ns``, connected
    through the veth."""

    def __init__(self, *args: Any, ns: Netns, agent: int, **kw: Any) -> None:
        super().__init__(*args, **kw)
        self.ns, self.agent = ns, agent
        with socket.socket() as router, socket.socket() as cloud:  # two distinct ports
            router.bind((ns.host_ip, 0))
            cloud.bind((ns.host_ip, 0))
            self.endpoint = f"tcp/{ns.host_ip}:{router.getsockname()[1]}"
            self.cloud_endpoint = f"tcp/{ns.host_ip}:{cloud.getsockname()[1]}"

    def _start(self, name: str, argv: list[str]) -> Any:
        direct = bool(self.cfg.cloud_direct)
        if name == "router":
            argv = [*argv, "--listen", self.endpoint]
        elif name == "cloud" and direct:
            argv = [*argv, "--access-listen", self.cloud_endpoint]
        elif name == f"agent-{self.agent}":
            via = ["--cloud-connect", self.cloud_endpoint] if direct else []
            inside = ["deploy.faults", "netns-exec", self.ns.name]
            argv = [*inside, *argv, "--connect", self.endpoint, *via]
        return super()._start(name, argv)


def netns_exec(argv: Sequence[str]) -> int:
    """``netns-exec NS MODULE ARGS...``: become ``python -m MODULE ARGS...`` inside ``NS``
    (same PID, so the launcher's readiness probe and signals still reach it)."""
    if len(argv) < 2:
        print("usage: python -m deploy.faults netns-exec NS MODULE [ARGS...]", file=sys.stderr)
        return 2
    ns, *cmd = argv
    os.execvp("ip", ["ip", "netns", "exec", ns, sys.executable, "-m", *cmd])
    return 1  # not reached

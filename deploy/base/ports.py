"""Free loopback ports for tests and benchmarks (one fleet per test, no collisions), and the
check that the ports a config will bind on this host are free before anything starts."""

from __future__ import annotations

import contextlib
import errno
import socket
from collections.abc import Callable, Iterable
from typing import NamedTuple

from deploy.base.config import DeployConfig, host_port


def free_port(kind: int = socket.SOCK_STREAM) -> int:
    """A port the kernel just reported free on 127.0.0.1."""
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def free_udp_block(n: int, avoid: Iterable[int] = ()) -> int:
    """A base port with n consecutive free UDP ports (vehicle i uses base + i - 1), none in
    ``avoid`` nor bound by TCP (the config refuses a port number used twice on one host)."""
    avoid = set(avoid)
    for _ in range(200):
        base = free_port(socket.SOCK_DGRAM)
        if base + n > 65535 or avoid.intersection(range(base, base + n)):
            continue
        with contextlib.ExitStack() as probes:
            try:
                for k in range(n):
                    for kind in (socket.SOCK_DGRAM, socket.SOCK_STREAM):
                        s = probes.enter_context(socket.socket(socket.AF_INET, kind))
                        s.bind(("127.0.0.1", base + k))
            except OSError:
                continue
            return base
    raise RuntimeError(f"no block of {n} free UDP ports on 127.0.0.1")


class FleetPorts(NamedTuple):
    """The router's and the cloud link's TCP ports and the vehicles' UDP base of one fleet."""

    router: int
    cloud: int
    base: int

    def overrides(self) -> dict[str, str]:
        return {
            "zenoh.router": f'"tcp/127.0.0.1:{self.router}"',
            "cloud.listen": f'"tcp/127.0.0.1:{self.cloud}"',
            "vehicles.base_port": str(self.base),
        }


def fleet_ports(n: int) -> FleetPorts:
    """Disjoint ports for a fleet of n on loopback (the config refuses a number used twice)."""
    router = free_port()
    cloud = free_port()
    while cloud == router:
        cloud = free_port()
    return FleetPorts(router, cloud, free_udp_block(n, avoid=(router, cloud)))


def loopback_overrides(n: int, name: str | None = None) -> dict[str, str]:
    """Config overrides putting a fleet of n on fresh ports with its own key prefix."""
    return {
        "fleet.n": str(n),
        "fleet.name": name or f"t{free_port()}",
        **fleet_ports(n).overrides(),
    }


class Binding(NamedTuple):
    """A local port a fleet's process will bind: the config key and value that give it."""

    key: str
    value: object
    proto: str  # "tcp" or "udp"
    host: str
    port: int


def config_bindings(cfg: DeployConfig) -> list[Binding]:
    """Every port ``circumnav up`` of ``cfg`` binds on this host (pure): the router's
    ``zenoh.router`` (TCP; UDP for ``udp/``, ``quic/``), the cloud's ``cloud.listen`` (TCP),
    each emulated vehicle's UDP ``vehicles.base_port + i - 1`` and each ``udpin:`` real
    vehicle's UDP port (the radio listens there)."""
    router = cfg.zenoh.router
    proto = "udp" if router.startswith(("udp/", "quic/")) else "tcp"
    out = [Binding("zenoh.router", router, proto, *host_port(router))]
    if cfg.cloud.listen:
        out.append(Binding("cloud.listen", cfg.cloud.listen, "tcp", *host_port(cfg.cloud.listen)))
    real = {r.agent for r in cfg.vehicles.real}
    base = cfg.vehicles.base_port
    out += [
        Binding("vehicles.base_port", base, "udp", "127.0.0.1", cfg.vehicles.port(i))
        for i in range(1, cfg.fleet.n + 1)
        if i not in real
    ]
    for k, r in enumerate(cfg.vehicles.real):
        mode, host, port = r.endpoint
        if mode == "udpin":
            out.append(Binding(f"vehicles.real[{k}].uri", r.uri, "udp", host, port))
    return out


def in_use(proto: str, host: str, port: int) -> bool:
    """True if binding ``proto`` ``host:port`` fails because the address is in use (TCP with
    SO_REUSEADDR, as listeners bind, so connections in TIME_WAIT do not count); a host that is
    not this machine's is not ours to check (False)."""
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    kind = socket.SOCK_STREAM if proto == "tcp" else socket.SOCK_DGRAM
    with socket.socket(family, kind) as s:
        if proto == "tcp":
            s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind((host, port))
        except OSError as exc:
            return exc.errno == errno.EADDRINUSE
    return False


def busy_port(cfg: DeployConfig, check: Callable[[str, str, int], bool] = in_use) -> str | None:
    """The first binding of :func:`config_bindings` that ``check`` finds taken, as one line
    naming the key and the port, or None when every one is free."""
    for b in config_bindings(cfg):
        if check(b.proto, b.host, b.port):
            value = f'"{b.value}"' if isinstance(b.value, str) else b.value
            return (
                f"{b.key} = {value}: {b.proto.upper()} port {b.port} is in use "
                "(expected a free port)"
            )
    return None

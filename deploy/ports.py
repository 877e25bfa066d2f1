"""Free loopback ports for tests and benchmarks (one fleet per test, no collisions)."""

from __future__ import annotations

import socket
from collections.abc import Iterable


def free_port(kind: int = socket.SOCK_STREAM) -> int:
    """A port the kernel just reported free on 127.0.0.1."""
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def free_udp_block(n: int, avoid: Iterable[int] = ()) -> int:
    """A base port with n consecutive free UDP ports (vehicle i uses base + i - 1), none of
    them in ``avoid`` nor bound by a TCP socket: the config refuses a port number used twice
    on one host, whatever the protocol (a router's TCP port inside the block was a random
    start-up failure of the fault suite)."""
    avoid = set(avoid)
    for _ in range(200):
        base = free_port(socket.SOCK_DGRAM)
        if base + n > 65535 or avoid.intersection(range(base, base + n)):
            continue
        socks = []
        try:
            for k in range(n):
                for kind in (socket.SOCK_DGRAM, socket.SOCK_STREAM):
                    s = socket.socket(socket.AF_INET, kind)
                    socks.append(s)
                    s.bind(("127.0.0.1", base + k))
            return base
        except OSError:
            continue
        finally:
            for s in socks:
                s.close()
    raise RuntimeError(f"no block of {n} free UDP ports on 127.0.0.1")


def fleet_ports(n: int) -> tuple[int, int]:
    """(router TCP port, vehicles' UDP base port), disjoint, for a fleet of n on loopback."""
    router = free_port()
    return router, free_udp_block(n, avoid=(router,))


def loopback_overrides(n: int, name: str | None = None) -> dict[str, str]:
    """Config overrides putting a fleet of n on fresh ports with its own key prefix."""
    router, base = fleet_ports(n)
    return {
        "fleet.n": str(n),
        "fleet.name": name or f"t{free_port()}",
        "zenoh.router": f'"tcp/127.0.0.1:{router}"',
        "vehicles.base_port": str(base),
    }

"""deploy.base.ports: the loopback ports a test or the fault suite gives a fleet never collide."""

import socket

import deploy.base.ports as ports
from deploy.base.config import load_config


def _scripted(monkeypatch, firsts):
    """free_port returns the given ports first (as a kernel might), then real free ones."""
    real = ports.free_port
    queue = list(firsts)
    monkeypatch.setattr(
        ports, "free_port", lambda kind=socket.SOCK_STREAM: queue.pop(0) if queue else real(kind)
    )


def test_a_udp_block_skips_a_port_a_tcp_socket_holds(monkeypatch):
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as tcp:
        tcp.bind(("127.0.0.1", 0))
        tcp.listen()
        held = tcp.getsockname()[1]
        _scripted(monkeypatch, [held - 1, held])  # blocks of 3 from here would cover it
        base = ports.free_udp_block(3)
        assert held not in range(base, base + 3)


def test_a_udp_block_skips_the_ports_it_is_told_to_avoid(monkeypatch):
    probe = ports.free_port(socket.SOCK_DGRAM)
    _scripted(monkeypatch, [probe])
    base = ports.free_udp_block(4, avoid=(probe + 2,))
    assert probe + 2 not in range(base, base + 4)


def test_fleet_ports_pass_the_configs_port_check():
    for _ in range(20):
        router, cloud, base = ports.fleet_ports(5)
        assert router != cloud
        assert router not in range(base, base + 5) and cloud not in range(base, base + 5)
        over = ports.loopback_overrides(5)
        load_config(None, over)  # raises ConfigError on a port used twice

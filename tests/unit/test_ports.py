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


def test_the_bindings_of_a_config_are_every_port_it_binds_here():
    cfg = load_config(
        None,
        {
            "fleet.n": "3",
            "zenoh.router": '"tcp/127.0.0.1:7001"',
            "cloud.listen": '"tcp/127.0.0.1:7002"',
            "vehicles.base_port": "15000",
            "vehicles.real": '[{agent = 2, uri = "udpin:0.0.0.0:15550"}]',
        },
    )
    got = [(b.key, b.proto, b.host, b.port) for b in ports.config_bindings(cfg)]
    assert got == [
        ("zenoh.router", "tcp", "127.0.0.1", 7001),
        ("cloud.listen", "tcp", "127.0.0.1", 7002),
        ("vehicles.base_port", "udp", "127.0.0.1", 15000),
        ("vehicles.base_port", "udp", "127.0.0.1", 15002),  # vehicle 2 is real
        ("vehicles.real[0].uri", "udp", "0.0.0.0", 15550),
    ]
    no_cloud = load_config(None, {"cloud.listen": '""', "zenoh.router": '"udp/127.0.0.1:7003"'})
    bound = ports.config_bindings(no_cloud)
    assert (bound[0].key, bound[0].proto) == ("zenoh.router", "udp")
    assert "cloud.listen" not in [b.key for b in bound]


def test_a_busy_port_is_one_line_naming_the_key_and_the_port():
    cfg = load_config(None, ports.loopback_overrides(2))
    assert ports.busy_port(cfg) is None  # fresh ports
    router = cfg.zenoh.router_endpoint[1]
    taken = {("tcp", router)}
    line = ports.busy_port(cfg, lambda proto, host, port: (proto, port) in taken)
    assert line == (
        f'zenoh.router = "tcp/127.0.0.1:{router}": TCP port {router} is in use '
        "(expected a free port)"
    )
    vehicle2 = cfg.vehicles.port(2)
    line = ports.busy_port(cfg, lambda proto, host, port: (proto, port) == ("udp", vehicle2))
    assert line == (
        f"vehicles.base_port = {cfg.vehicles.base_port}: UDP port {vehicle2} is in use "
        "(expected a free port)"
    )


def test_in_use_sees_a_listener_and_a_bound_udp_socket_but_not_time_wait():
    with socket.create_server(("127.0.0.1", 0)) as server:
        port = server.getsockname()[1]
        assert ports.in_use("tcp", "127.0.0.1", port)
        with socket.create_connection(("127.0.0.1", port)) as client:
            server.accept()[0].close()
            client.close()
    assert not ports.in_use("tcp", "127.0.0.1", port)  # its connection in TIME_WAIT only
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as udp:
        udp.bind(("127.0.0.1", 0))
        assert ports.in_use("udp", "127.0.0.1", udp.getsockname()[1])
    assert not ports.in_use("tcp", "192.0.2.1", 7447)  # not this host's address: not ours

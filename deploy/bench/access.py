"""The cloud access round trip in isolation: router and cloud alone, or a bare server.

An access is a ``RowRequest`` for the neighbour's row then the acknowledged ``RowUpload`` of
the agent's own, on its access channel (:func:`deploy.base.wire.request_key`), over the cloud's
direct link or through the router.  :func:`isolation` runs agent-like clients against the real
cloud; :func:`transport_floor` against a bare server answering constant replies in Zenoh's
callback (no validation, no store): what of the round trip and the CPU is Zenoh's.
"""

from __future__ import annotations

import json
import multiprocessing as mp
import queue
import sys
import tempfile
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import msgpack

from agent.core.row import CloudRow
from deploy.base import orphan, wire
from deploy.base.config import QosSection
from deploy.base.qos import declare_publisher
from deploy.base.session import (
    client_config,
    cloud_link_config,
    direct,
    on_stop_signals,
    open_session,
    write_ready,
)
from deploy.bench.common import loopback, pct, start_cloud, start_router
from deploy.launch.supervise import Supervisor, ready_file

REPLY_TIMEOUT_S = 5.0


@dataclass(frozen=True, slots=True)
class _Server:
    """What serves the accesses: ``endpoint`` (the cloud's direct link with ``direct_link``,
    else the router) for fleet ``fleet`` of ``n`` rows."""

    endpoint: str
    direct_link: bool
    fleet: str
    n: int


class _Channel:
    """A client's access channel as agent ``agent``: a request publisher and the replies."""

    def __init__(self, session: Any, p: str, agent: int) -> None:
        self.replies: queue.SimpleQueue[bytes] = queue.SimpleQueue()
        self.pub = declare_publisher(session, wire.request_key(p, agent), "access", QosSection())
        on_reply = direct(lambda s: self.replies.put(s.payload.to_bytes()))
        self.sub = session.declare_subscriber(wire.reply_key(p, agent), on_reply)

    def ask(self, msg: wire.RowRequest | wire.RowUpload) -> Any:
        """The body of the reply to ``msg``; None if none came in time."""
        self.pub.put(wire.encode(msg))
        while True:  # skip a late answer to an earlier request
            try:
                reply = wire.decode(self.replies.get(timeout=REPLY_TIMEOUT_S), wire.CloudReply)
            except queue.Empty:
                return None
            if reply.req == msg.req:
                return reply.body

    def close(self) -> None:
        self.sub.undeclare()
        self.pub.undeclare()


def _client(server: _Server, agent: int, count: int, duration: float, out: Any) -> None:
    """``count`` accesses back to back (or for ``duration`` s if 0); puts ("ok", agent, round
    trips [s]) or ("error", agent, why) on ``out``."""
    p, j = wire.prefix(server.fleet), agent % server.n + 1
    link = cloud_link_config if server.direct_link else client_config
    with open_session(link([server.endpoint]), 10.0) as s:
        for a in (agent, j):  # both rows exist, so the downloads return rows
            seed = _Channel(s, p, a)
            seed.ask(wire.RowUpload(0, CloudRow(a, 0.0, (1.0, 0.0), 1.0, 0.0)))
            seed.close()
        channel = _Channel(s, p, agent)
        rtts: list[float] = []
        number, tau = 0, 1.0
        t_end = time.perf_counter() + duration
        while (count and len(rtts) < count) or (not count and time.perf_counter() < t_end):
            t0 = time.perf_counter()
            row = CloudRow(agent, tau, (1.0, 0.0), 1.0, tau + 0.5)
            got = channel.ask(wire.RowRequest(number + 1, j))
            ack = channel.ask(wire.RowUpload(number + 2, row))
            rtts.append(time.perf_counter() - t0)
            if not (isinstance(got, CloudRow) and isinstance(ack, wire.WriteAck)):
                out.put(("error", agent, f"download {got!r}, upload {ack!r}"))
                return
            number, tau = number + 2, tau + 1e-3
        channel.close()
    out.put(("ok", agent, rtts))


def _bare_cloud(router: str, fleet: str, listen: str | None, ready: Path) -> None:
    """The transport floor's server (``python -m deploy.bench.access``): constant replies (a
    row, an ack) from Zenoh's callback until SIGINT or SIGTERM; with ``listen`` itself a router
    listening there, as the cloud's direct link."""
    p = wire.prefix(fleet)
    ack = wire.WriteAck(1, 1.0, True, "")
    replies = {
        "row_request": msgpack.unpackb(
            wire.encode(wire.CloudReply(1, CloudRow(1, 1.0, (1.0, 0.0), 1.0, 1.5)))
        ),
        "row_upload": msgpack.unpackb(wire.encode(wire.CloudReply(1, ack))),
    }
    conf = client_config([router])
    if listen is not None:
        conf.insert_json5("mode", json.dumps("router"))
        conf.insert_json5("listen/endpoints", json.dumps([listen]))
    stop = threading.Event()
    restore_signals = on_stop_signals(stop.set)
    with open_session(conf, 10.0) as s:
        publishers: dict[str, Any] = {}

        def on_request(sample: Any) -> None:
            msg = msgpack.unpackb(sample.payload.to_bytes())  # only the number is read
            key = str(sample.key_expr).replace("/cloud/req/", "/cloud/rep/")
            if (pub := publishers.get(key)) is None:
                pub = publishers[key] = declare_publisher(s, key, "access", QosSection())
            pub.put(msgpack.packb({**replies[msg["k"]], "req": msg["req"]}))

        sub = s.declare_subscriber(wire.request_key(p, "*"), direct(on_request))
        write_ready(ready, {})
        stop.wait(300)
        sub.undeclare()
    restore_signals()


def _accesses(
    server: _Server,
    samples: int,
    clients: int,
    duration: float,
    sup: Supervisor,
    cpu_of: tuple[str, ...],
) -> tuple[list[float], list[float], dict[str, float]]:
    """One client alone for ``samples`` accesses, then ``clients`` at once for ``duration`` s:
    (lone round trips, concurrent round trips) [s] and the CPU [s] that the children
    ``cpu_of`` of ``sup`` used over the concurrent phase."""
    ctx = mp.get_context("spawn")
    q = ctx.Queue()

    def run(agent: int, count: int, seconds: float) -> Any:
        pr = ctx.Process(target=_client, args=(server, agent, count, seconds, q))
        pr.start()
        return pr

    def cpu_s() -> dict[str, float]:
        return {k: sup.children[k].resource_usage().cpu_s for k in cpu_of}

    lone = run(1, samples, 0.0)
    kind, _, rtts = q.get(timeout=120)
    lone.join(10)
    if kind != "ok":
        raise RuntimeError(f"latency client failed: {rtts}")
    cpu0 = cpu_s()
    procs = [run(a, 0, duration) for a in range(1, clients + 1)]
    results = [q.get(timeout=120) for _ in procs]
    for pr in procs:
        pr.join(10)
    if failed := [r for r in results if r[0] != "ok"]:
        raise RuntimeError(f"throughput clients failed: {failed}")
    used = {k: v - cpu0[k] for k, v in cpu_s().items()}
    return rtts, [x for r in results for x in r[2]], used


def transport_floor(
    samples: int = 3000, clients: int = 4, duration: float = 3.0, direct: bool = False
) -> dict[str, Any]:
    """The accesses of :func:`isolation` against :func:`_bare_cloud`; ``direct``: the clients
    connect to the server itself (in router mode), not through the router."""
    router, listen = loopback(), loopback() if direct else None
    fleet, n = "bench", max(clients, 2)
    with tempfile.TemporaryDirectory() as tmp, Supervisor(Path(tmp) / "logs") as sup:
        start_router(sup, router, Path(tmp))
        ready = Path(tmp) / "server.ready"
        argv = ["deploy.bench.access", router, fleet, listen or "-", str(ready)]
        sup.start("server", argv).wait_ready(ready_file(ready), 30)
        at = _Server(listen or router, False, fleet, n)
        rtts, conc, used = _accesses(at, samples, clients, duration, sup, ("server",))
    return {
        "direct": direct,
        "access_rtt_p50_ms": 1e3 * pct(rtts, 0.5),
        "access_rtt_p99_ms": 1e3 * pct(rtts, 0.99),
        "throughput_clients": clients,
        "throughput_accesses_per_s": len(conc) / duration,
        "throughput_rtt_p99_ms": 1e3 * pct(conc, 0.99),
        "server_cpu_per_access_us": 1e6 * used["server"] / max(len(conc), 1),
    }


def isolation(
    samples: int = 3000,
    clients: int = 4,
    duration: float = 3.0,
    durability: str = "process",
    direct: bool = True,
) -> dict[str, Any]:
    """Router and cloud alone: one client's access round trips, then ``clients`` at once;
    ``direct``: on the cloud's direct link (``cloud.listen``), otherwise through the router."""
    router, listen = loopback(), loopback() if direct else None
    fleet, n = "bench", max(clients, 2)
    with tempfile.TemporaryDirectory() as tmp, Supervisor(Path(tmp) / "logs") as sup:
        start_router(sup, router, Path(tmp))
        start_cloud(sup, Path(tmp), fleet, n, router, durability, listen)
        at = _Server(listen or router, direct, fleet, n)
        rtts, conc, used = _accesses(at, samples, clients, duration, sup, ("cloud", "router"))
    total, cloud_cpu = len(conc), used["cloud"]
    return {
        "direct_link": direct,
        "durability": durability,
        "samples": len(rtts),
        "access_rtt_p50_ms": 1e3 * pct(rtts, 0.5),
        "access_rtt_p99_ms": 1e3 * pct(rtts, 0.99),
        "access_rtt_max_ms": 1e3 * max(rtts),
        "throughput_clients": clients,
        "throughput_accesses_per_s": total / duration,
        "throughput_rtt_p50_ms": 1e3 * pct(conc, 0.5),
        "throughput_rtt_p99_ms": 1e3 * pct(conc, 0.99),
        "throughput_cloud_cpu_pct": 100.0 * cloud_cpu / duration,
        "throughput_router_cpu_pct": 100.0 * used["router"] / duration,
        "cloud_cpu_per_access_us": 1e6 * cloud_cpu / max(total, 1),
        "cloud_capacity_per_core_accesses_per_s": total / cloud_cpu if cloud_cpu > 0 else None,
        "targets": {"p50_ms": 0.5, "p99_ms": 2.0, "accesses_per_s": 5000},
    }


if __name__ == "__main__":  # the bare server: ROUTER FLEET LISTEN|- READY_FILE
    orphan.die_with_launcher()
    router, fleet, listen, ready = sys.argv[1:5]
    _bare_cloud(router, fleet, None if listen == "-" else listen, Path(ready))

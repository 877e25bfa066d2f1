"""The cloud's capacity: the most accesses per second it sustains under an offered load.

The closed-loop clients of :func:`deploy.bench.access.isolation` spend about as much CPU per
access as the cloud, so on a small machine they are the limit.  Here each load process plays
``per_client`` agents at once on one session, each sending its next request from the reply's
callback: the cloud's group commit sees a queue and the figure is the cloud's.  Every reply is
checked like an agent's; a wrong or missing one is an error.
"""

from __future__ import annotations

import contextlib
import multiprocessing as mp
import tempfile
import threading
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from agent.core.row import CloudRow
from deploy.base import wire
from deploy.base.config import QosSection
from deploy.base.qos import declare_publisher
from deploy.base.session import client_config, cloud_link_config, direct, open_session
from deploy.bench.common import loopback, pct, start_cloud, start_router, stop_all
from deploy.launch.supervise import Supervisor

CONFIGURED = QosSection()
"""The load's request publishers by default: the config's controls, as agents'."""


@dataclass
class _Agent:
    """One played agent's access in progress."""

    i: int
    j: int
    pub: Any
    number: int = 0
    started: float = 0.0
    tau: float = 1.0
    reading: bool = True
    done: bool = False


@dataclass
class _Load:
    """A load process's round trips [s] completed in the window [``t_open``, ``t_close``)
    (wall time [s]), every access completed at all, and the errors."""

    remaining: int
    t_open: float = 0.0
    t_close: float = 0.0
    rtts: list[float] = field(default_factory=list)
    completed: int = 0
    errors: list[str] = field(default_factory=list)
    lock: threading.Lock = field(default_factory=threading.Lock)
    finished: threading.Event = field(default_factory=threading.Event)

    def next_access(self, a: _Agent, now: float) -> None:
        """Start ``a``'s next access (its download), or retire it once the window closed."""
        if time.time() >= self.t_close:
            a.done = True
            with self.lock:
                self.remaining -= 1
                if self.remaining == 0:
                    self.finished.set()
            return
        a.started, a.reading = now, True
        a.number += 1
        a.pub.put(wire.encode(wire.RowRequest(a.number, a.j)))

    def on_reply(self, a: _Agent) -> Any:
        """The callback of ``a``'s replies: the next request leaves from it."""

        def handle(sample: Any) -> None:
            try:
                reply = wire.decode(sample.payload.to_bytes(), wire.CloudReply)
            except wire.WireError as exc:
                self.errors.append(f"agent {a.i}: undecodable reply: {exc}")
                return
            if a.done or reply.req != a.number:
                return  # not the answer to the request in flight
            if a.reading:
                self._upload(a, reply.body)
            else:
                self._completed(a, reply.body)

        return handle

    def _upload(self, a: _Agent, body: Any) -> None:
        if not isinstance(body, CloudRow | wire.NoRow):
            self.errors.append(f"agent {a.i}: download got {body!r}")
        a.reading = False
        a.number += 1
        a.tau += 1e-3
        row = CloudRow(a.i, a.tau, (1.0, 0.0), 1.0, a.tau + 0.5)
        a.pub.put(wire.encode(wire.RowUpload(a.number, row)))

    def _completed(self, a: _Agent, body: Any) -> None:
        if not (isinstance(body, wire.WriteAck) and body.accepted):
            self.errors.append(f"agent {a.i}: upload got {body!r}")
        now, wall = time.perf_counter(), time.time()
        with self.lock:
            self.completed += 1
            if self.t_open <= wall < self.t_close:
                self.rtts.append(now - a.started)
        self.next_access(a, now)


@dataclass(frozen=True, slots=True)
class _Offer:
    """What every load process plays: against ``endpoint`` (the router with ``via_router``,
    else the cloud's direct link) for ``warmup`` + ``duration`` s, requests with ``qos``."""

    endpoint: str
    fleet: str
    n: int
    warmup: float
    duration: float
    via_router: bool
    qos: QosSection


def _load_client(offer: _Offer, agents: list[int], go: Any, start: Any, out: Any) -> None:
    """Play ``agents``: put ("ready",) once declared, wait for ``go``, run from wall time
    ``start.value`` and put the accesses completed in the last ``duration`` s."""
    p, load = wire.prefix(offer.fleet), _Load(len(agents))
    link = client_config if offer.via_router else cloud_link_config
    with open_session(link([offer.endpoint]), 10.0) as s:
        played, subs = [], []
        for i in agents:
            pub = declare_publisher(s, wire.request_key(p, i), "access", offer.qos)
            played.append(a := _Agent(i, i % offer.n + 1, pub))
            subs.append(s.declare_subscriber(wire.reply_key(p, i), direct(load.on_reply(a))))
        out.put(("ready",))
        if not go.wait(60.0):
            out.put(([], 0, ["never told to start"]))
            return
        load.t_open = start.value + offer.warmup
        load.t_close = load.t_open + offer.duration
        time.sleep(max(0.0, start.value - time.time()))  # the processes start together
        for a in played:
            load.next_access(a, time.perf_counter())
        if not load.finished.wait(load.t_close - time.time() + 10.0):
            missing = [a.i for a in played if not a.done]
            load.errors.append(f"agents {missing}: a request got no reply")
        for sub in subs:
            sub.undeclare()
    out.put((load.rtts, load.completed, load.errors))


def capacity(
    clients: int = 2,
    per_client: int = 16,
    warmup: float = 1.0,
    duration: float = 3.0,
    durability: str = "process",
    direct_link: bool = True,
    qos: QosSection = CONFIGURED,
) -> dict[str, Any]:
    """Router and cloud alone under ``clients`` load processes of ``per_client`` agents: the
    accesses per second completed over ``duration`` s after ``warmup`` s, their round trips,
    and the CPU of the cloud, the router and the load meanwhile."""
    router, listen = loopback(), loopback() if direct_link else None
    fleet, n = "capacity", clients * per_client
    ctx = mp.get_context("spawn")
    with tempfile.TemporaryDirectory() as tmp, Supervisor(Path(tmp) / "logs") as sup:
        t = Path(tmp)
        start_router(sup, router, t)
        start_cloud(sup, t, fleet, n, router, durability, listen)
        q = ctx.Queue()
        go, start = ctx.Event(), ctx.Value("d", 0.0)
        offer = _Offer(listen or router, fleet, n, warmup, duration, listen is None, qos)
        k = per_client
        blocks = [list(range(c * k + 1, (c + 1) * k + 1)) for c in range(clients)]
        procs = {
            f"load-{c}": ctx.Process(target=_load_client, args=(offer, b, go, start, q))
            for c, b in enumerate(blocks)
        }
        for pr in procs.values():
            pr.start()
        try:
            import psutil

            def cpu_s() -> dict[str, float]:
                out = {k: sup.children[k].resource_usage().cpu_s for k in ("cloud", "router")}
                with contextlib.suppress(psutil.Error):
                    load = (psutil.Process(pr.pid).cpu_times() for pr in procs.values())
                    out["load"] = sum(c.user + c.system for c in load)
                return out

            for _ in procs:  # every load process connected and declared
                if q.get(timeout=60) != ("ready",):
                    raise RuntimeError("capacity: a load process failed to start")
            start.value = time.time() + 0.2
            go.set()
            time.sleep(max(0.0, start.value + warmup - time.time()))  # the window's CPU only
            cpu0 = cpu_s()
            time.sleep(max(0.0, start.value + warmup + duration - time.time()))
            cpu1 = cpu_s()
            results = [q.get(timeout=60) for _ in procs]
        finally:
            stop_all(None, procs, 10.0)
    rtts = [x for r in results for x in r[0]]
    errors = [e for r in results for e in r[2]]
    cpu = {k: cpu1[k] - cpu0[k] for k in cpu1 if k in cpu0}
    total = len(rtts)
    return {
        "direct_link": listen is not None,
        "load_qos": asdict(qos),
        "durability": durability,
        "load_processes": clients,
        "agents_in_flight": n,
        "window_s": duration,
        "accesses": total,
        "accesses_completed_in_all": sum(r[1] for r in results),
        "accesses_per_s": total / duration,
        "access_rtt_p50_ms": 1e3 * pct(rtts, 0.5),
        "access_rtt_p99_ms": 1e3 * pct(rtts, 0.99),
        "cpu_pct": {k: round(100.0 * v / duration, 1) for k, v in cpu.items()},
        "cloud_cpu_per_access_us": 1e6 * cpu.get("cloud", 0.0) / max(total, 1),
        "errors": errors[:20],
        "error_count": len(errors),
        "target_accesses_per_s": 5000,
    }


SHAPES: tuple[tuple[int, int], ...] = ((2, 16), (3, 12), (4, 8))
"""(load processes, agents each) tried by :func:`sweep`: the best depends on the machine."""


def sweep(shapes: tuple[tuple[int, int], ...] = SHAPES, **kw: Any) -> dict[str, Any]:
    """:func:`capacity` for each of ``shapes``: every run and the ``best``."""
    runs = [capacity(clients=c, per_client=k, **kw) for c, k in shapes]
    best = max(runs, key=lambda r: r["accesses_per_s"])
    return {"best": best, "runs": runs}

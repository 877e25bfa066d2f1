"""The cloud's capacity: the most accesses per second it sustains under an offered load.

The closed-loop clients of :func:`deploy.bench.runtime.isolation` (one agent per client
process, one access at a time) measure what four agent processes get out of the cloud on
two cores, and on this machine they are the limit: each spends as much CPU per access as the
cloud.  Here each load process plays ``per_client`` agents at once on one Zenoh session (one
direct link), every agent doing what an agent does -- download the neighbour's row, then the
acknowledged upload of its own, then the next access -- with the next request sent from the
reply's callback.  So up to ``clients * per_client`` accesses are in flight, the cloud's
group commit and Zenoh's batching see a queue, and the figure is the cloud's, not the
clients'.  Every reply is decoded and checked like an agent's (a row or ``NoRow`` for the
download, an accepted ``WriteAck`` for the upload); a wrong or missing one is an error.
"""

from __future__ import annotations

import contextlib
import multiprocessing as mp
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from agent.core.row import CloudRow
from deploy.base import wire
from deploy.base.ports import free_port
from deploy.base.session import client_config, cloud_link_config, direct, open_session
from deploy.bench.runtime import _pct, _start_cloud, _start_router
from deploy.launch.supervise import Supervisor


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
class _Tally:
    """What a load process saw: accesses completed inside the window, their round trips,
    every access completed at all, and the errors."""

    rtts: list[float] = field(default_factory=list)
    completed: int = 0
    errors: list[str] = field(default_factory=list)


def _load_client(
    endpoint: str,
    fleet: str,
    agents: list[int],
    n: int,
    go: Any,
    start: Any,
    warmup: float,
    duration: float,
    out: Any,
    via_router: bool = False,
) -> None:
    """Play ``agents`` (ids in 1..n) against the cloud at ``endpoint``: report ("ready",)
    once declared on ``out``, wait for ``go``, then run from wall time ``start.value`` for
    ``warmup + duration`` s and report the accesses completed in the last ``duration`` s.
    ``via_router``: ``endpoint`` is the router (the channel goes through it), otherwise it is
    the cloud's direct link."""
    import zenoh

    p = wire.prefix(fleet)
    tally = _Tally()
    lock = threading.Lock()
    finished = threading.Event()
    remaining = [len(agents)]
    conf = client_config([endpoint]) if via_router else cloud_link_config([endpoint])
    with open_session(conf, 10.0) as s:
        played = {
            i: _Agent(i, i % n + 1, s.declare_publisher(wire.request_key(p, i))) for i in agents
        }

        def next_access(a: _Agent, now: float) -> None:
            if time.time() >= t_close:
                a.done = True
                with lock:
                    remaining[0] -= 1
                    if remaining[0] == 0:
                        finished.set()
                return
            a.started, a.reading = now, True
            a.number += 1
            a.pub.put(wire.encode(wire.RowRequest(a.number, a.j)))

        def on_reply(a: _Agent) -> Any:
            def handle(sample: zenoh.Sample) -> None:
                try:
                    reply = wire.decode(sample.payload.to_bytes(), wire.CloudReply)
                except wire.WireError as exc:
                    tally.errors.append(f"agent {a.i}: undecodable reply: {exc}")
                    return
                if a.done or reply.req != a.number:
                    return  # not the answer to the request in flight
                if a.reading:
                    if not isinstance(reply.body, CloudRow | wire.NoRow):
                        tally.errors.append(f"agent {a.i}: download got {reply.body!r}")
                    a.reading = False
                    a.number += 1
                    a.tau += 1e-3
                    row = CloudRow(a.i, a.tau, (1.0, 0.0), 1.0, a.tau + 0.5)
                    a.pub.put(wire.encode(wire.RowUpload(a.number, row)))
                    return
                body = reply.body
                if not (isinstance(body, wire.WriteAck) and body.accepted):
                    tally.errors.append(f"agent {a.i}: upload got {body!r}")
                now = time.perf_counter()
                wall = time.time()
                with lock:
                    tally.completed += 1
                    if t_open <= wall < t_close:
                        tally.rtts.append(now - a.started)
                next_access(a, now)

            return handle

        subs = [
            s.declare_subscriber(wire.reply_key(p, a.i), direct(on_reply(a)))
            for a in played.values()
        ]
        out.put(("ready",))
        if not go.wait(60.0):
            out.put(([], 0, ["never told to start"]))
            return
        t_open, t_close = start.value + warmup, start.value + warmup + duration
        time.sleep(max(0.0, start.value - time.time()))  # the processes start together
        for a in played.values():
            next_access(a, time.perf_counter())
        if not finished.wait(t_close - time.time() + 10.0):
            missing = [a.i for a in played.values() if not a.done]
            tally.errors.append(f"agents {missing}: a request got no reply")
        for sub in subs:
            sub.undeclare()
    out.put((tally.rtts, tally.completed, tally.errors))


def capacity(
    clients: int = 2,
    per_client: int = 16,
    warmup: float = 1.0,
    duration: float = 3.0,
    durability: str = "process",
    direct_link: bool = True,
) -> dict[str, Any]:
    """Router and cloud alone, ``clients`` load processes each playing ``per_client`` agents
    at once (:func:`_load_client`): the accesses per second the cloud completes over
    ``duration`` s after ``warmup`` s, their round trips under that load, and the CPU of the
    cloud, the router and the load processes meanwhile."""
    router = f"tcp/127.0.0.1:{free_port()}"
    listen = f"tcp/127.0.0.1:{free_port()}" if direct_link else None
    fleet, n = "capacity", clients * per_client
    ctx = mp.get_context("spawn")
    with tempfile.TemporaryDirectory() as tmp, Supervisor(Path(tmp) / "logs") as sup:
        t = Path(tmp)
        _start_router(sup, router, t)
        _start_cloud(sup, t, fleet, n, router, durability, listen)
        q = ctx.Queue()
        go, start = ctx.Event(), ctx.Value("d", 0.0)
        procs = [
            ctx.Process(
                target=_load_client,
                args=(
                    listen or router,
                    fleet,
                    list(range(c * per_client + 1, (c + 1) * per_client + 1)),
                    n,
                    go,
                    start,
                    warmup,
                    duration,
                    q,
                    listen is None,
                ),
            )
            for c in range(clients)
        ]
        for pr in procs:
            pr.start()
        try:
            import psutil

            def cpu_s() -> dict[str, float]:
                out = {k: sup.children[k].resource_usage().cpu_s for k in ("cloud", "router")}
                with contextlib.suppress(psutil.Error):
                    out["load"] = sum(
                        sum(psutil.Process(pr.pid).cpu_times()[:2]) for pr in procs
                    )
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
            for pr in procs:
                pr.join(10)
                if pr.is_alive():
                    pr.kill()
    rtts = [x for r in results for x in r[0]]
    errors = [e for r in results for e in r[2]]
    cpu = {k: cpu1[k] - cpu0[k] for k in cpu1 if k in cpu0}
    total = len(rtts)
    return {
        "direct_link": listen is not None,
        "durability": durability,
        "load_processes": clients,
        "agents_in_flight": n,
        "window_s": duration,
        "accesses": total,
        "accesses_completed_in_all": sum(r[1] for r in results),
        "accesses_per_s": total / duration,
        "access_rtt_p50_ms": 1e3 * _pct(rtts, 0.5),
        "access_rtt_p99_ms": 1e3 * _pct(rtts, 0.99),
        "cpu_pct": {k: round(100.0 * v / duration, 1) for k, v in cpu.items()},
        "cloud_cpu_per_access_us": 1e6 * cpu.get("cloud", 0.0) / max(total, 1),
        "errors": errors[:20],
        "error_count": len(errors),
        "target_accesses_per_s": 5000,
    }


SHAPES: tuple[tuple[int, int], ...] = ((2, 16), (3, 12), (4, 8))
"""(load processes, agents each) tried by :func:`sweep`: on two cores the load processes
compete with the cloud, so the best shape depends on the machine."""


def sweep(shapes: tuple[tuple[int, int], ...] = SHAPES, **kw: Any) -> dict[str, Any]:
    """:func:`capacity` for each of ``shapes``: the most accesses per second the cloud
    sustained (``best``) and every run."""
    runs = [capacity(clients=c, per_client=k, **kw) for c, k in shapes]
    best = max(runs, key=lambda r: r["accesses_per_s"])
    return {"best": best, "runs": runs}

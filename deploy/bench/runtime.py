"""``circumnav bench runtime``: latency and throughput of the distributed runtime.

1. In isolation (router + cloud only): the cloud access round trip as an agent does it
   (download the neighbour's row, then the acknowledged upload of its own), p50 and p99, and
   the most accesses per second the cloud sustains with several concurrent client processes;
   three ways: the access channel on the cloud's direct link (what agents do by default,
   ``cloud.listen``), the same channel through the router, and Zenoh's storage semantics
   (two gets through the router, ``cloud.access = "queries"``); and the channel as UDP
   datagrams (``fastpath.cloud``, what agents do on the fast path).  Then the cloud's capacity
   (:mod:`deploy.bench.capacity`): load processes playing many agents at once, so that
   the figure is the cloud's and not four closed-loop clients'.
2. The transport floor: the same clients, the same access pattern, against a bare server
   that answers constant replies in Zenoh's callback thread (no validation, no store), on
   the direct link and through the router: what of the round trip and of the cloud's CPU is
   zenoh-python's and not ours.
3. With the whole fleet running (5, 20, 50 agent processes): the access round trip seen by the
   agents, the latency from a mocap pose to the setpoint leaving for the vehicle, and CPU and
   memory per process; before each fleet, its floor (:mod:`deploy.bench.fleet_floor`): the same
   pose -> command chain with bare echo agents, what the transport and the machine allow.
   Then each fleet again on the fast path (``fastpath.enabled``, :mod:`deploy.base.fastpath`):
   poses and commands as UDP datagrams, the rest on Zenoh.

Numbers are medians/percentiles of one run on a shared machine: compare side by side.
"""

from __future__ import annotations

import json
import math
import multiprocessing as mp
import queue
import statistics
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import msgpack

from agent.core.row import CloudRow
from deploy.base import wire
from deploy.base.config import load_config
from deploy.base.ports import free_port, loopback_overrides
from deploy.base.session import client_config, cloud_link_config, open_session
from deploy.launch.supervise import Supervisor, ready_file


def _pct(xs: list[float], q: float) -> float:
    if not xs:
        return math.nan
    xs = sorted(xs)
    return xs[min(len(xs) - 1, int(q * len(xs)))]


def quantile_ci(
    xs: list[float], q: float, level: float = 0.95
) -> tuple[float | None, float | None] | None:
    """A distribution-free ``level`` confidence interval of the ``q``-quantile of the
    population that ``xs`` samples, from its order statistics: the number of samples below the
    true quantile is Binomial(n, q).  An end is None when ``xs`` is too small to bound it on
    that side (the upper end of a p99 at 95 %: fewer than 367 samples, as 0.99^n > 2.5 %);
    None for no samples."""
    n = len(xs)
    if n == 0:
        return None
    s, a = sorted(xs), (1.0 - level) / 2.0
    lq, lp = math.log(q), math.log1p(-q)
    cdf, below = 0.0, []  # below[k] = P(B <= k - 1) = P(B < k), k = 0..n
    for k in range(n + 1):
        below.append(cdf)
        cdf += math.exp(
            math.lgamma(n + 1) - math.lgamma(k + 1) - math.lgamma(n - k + 1) + k * lq
            + (n - k) * lp
        )
    # x_(k) (1-based) <= Q exactly when B >= k: P(x_(lo) <= Q) = 1 - P(B < lo) >= 1 - a
    lo = max((k for k in range(1, n + 1) if below[k] <= a), default=None)
    hi = next((k for k in range(1, n + 1) if below[k] >= 1.0 - a), None)  # P(B < hi) >= 1 - a
    return None if lo is None else s[lo - 1], None if hi is None else s[hi - 1]


def _quantiles_ms(xs: list[float]) -> dict[str, Any]:
    """p50, p99 and max [ms] of round trips [s], with their count and the p99's 95 %
    confidence interval (``p99_ci95``: [low, high], high None when the samples cannot bound
    it, see :func:`quantile_ci`)."""
    ci = quantile_ci(xs, 0.99) or (None, None)
    return {"n": len(xs), "p50": 1e3 * _pct(xs, 0.5), "p99": 1e3 * _pct(xs, 0.99),
            "max": 1e3 * max(xs) if xs else math.nan,
            "p99_ci95": [None if end is None else 1e3 * end for end in ci]}


def machine_floor(duration: float, period: float = 1e-3) -> dict[str, float]:
    """How late this machine wakes a sleeping thread: a loop that sleeps ``period`` [s] in
    ``select`` for ``duration`` [s] and records every oversleep.

    ``random_wait_p99_ms`` is the 99th percentile of the wait an event arriving at a random
    instant would see before a process that is ready for it runs (the residual of the
    stall it lands in): no latency sampled on this machine can have a p99 below it.
    """
    import select

    stalls: list[float] = []
    t0 = last = time.monotonic()
    wakeups = 0
    while last - t0 < duration:
        select.select([], [], [], period)
        now = time.monotonic()
        late = now - last - period
        if late > 0.0:
            stalls.append(late)
        last = now
        wakeups += 1
    total = last - t0
    return {
        "duration_s": round(total, 3),
        "wakeups": wakeups,
        "oversleep_p50_ms": 1e3 * _pct(stalls, 0.5),
        "oversleep_p99_ms": 1e3 * _pct(stalls, 0.99),
        "oversleep_max_ms": 1e3 * max(stalls, default=0.0),
        "stalls_over_10ms": sum(1 for x in stalls if x > 0.01),
        "time_in_stalls_over_10ms_pct": 100.0 * sum(x for x in stalls if x > 0.01) / total,
        "random_wait_p99_ms": 1e3 * residual_wait_quantile(stalls, total, 0.99),
    }


def residual_wait_quantile(stalls: list[float], total: float, q: float) -> float:
    """The ``q`` quantile of the wait [s] of an event arriving at a uniformly random instant
    of a ``total`` [s] timeline with these stalls: landing in a stall of length L it waits
    the rest of it, so P(wait > x) = Σ max(L - x, 0) / total."""

    def exceed(x: float) -> float:
        return sum(s - x for s in stalls if s > x) / total

    lo, hi = 0.0, max(stalls, default=0.0)
    for _ in range(60):  # bisection: exceed is continuous and decreasing
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if exceed(mid) > 1.0 - q else (lo, mid)
    return hi


def _floor_proc(duration: float, out: Any) -> None:
    out.put(machine_floor(duration))


def _client(
    router: str,
    fleet: str,
    agent: int,
    n: int,
    count: int,
    duration: float,
    out: Any,
    access: str = "channel",
    channel_at: str | None = None,
    fast_at: tuple[str, int] | None = None,
) -> None:
    """One agent-like client: ``count`` accesses back to back (or for ``duration`` s), each a
    download of the neighbour's row then the acknowledged upload of its own, the way agents
    do it (``access`` = ``cloud.access``: ``"channel"`` or ``"queries"``, or ``"datagram"``:
    the channel as ``FastRequest`` datagrams to the cloud's ``fast_at``, as agents on the fast
    path do; ``channel_at``: the cloud's direct link, which then carries the channel)."""
    import contextlib
    import socket

    import zenoh

    p = wire.prefix(fleet)
    j = agent % n + 1
    rtts: list[float] = []
    replies: queue.SimpleQueue[bytes] = queue.SimpleQueue()
    with contextlib.ExitStack() as sessions:
        s = sessions.enter_context(open_session(client_config([router]), 10.0))
        via = s
        if channel_at is not None:
            via = sessions.enter_context(open_session(cloud_link_config([channel_at]), 10.0))
        req = via.declare_publisher(wire.request_key(p, agent))

        def on_reply(sample: Any) -> None:
            replies.put(sample.payload.to_bytes())

        sub = via.declare_subscriber(
            wire.reply_key(p, agent), zenoh.handlers.Callback(on_reply, indirect=False)
        )
        number = 0

        udp = sessions.enter_context(socket.socket(socket.AF_INET, socket.SOCK_DGRAM))
        udp.bind(("127.0.0.1", 0))
        udp.settimeout(5.0)

        def channel(msg: wire.RowRequest | wire.RowUpload) -> Any:
            if fast_at is not None:  # as FastInbox and ZenohTransport do it
                udp.sendto(wire.encode(wire.FastRequest(agent, msg)), fast_at)
            else:
                req.put(wire.encode(msg))
            while True:  # skip a late answer to an earlier request
                try:
                    data = udp.recv(wire.MAX_PAYLOAD) if fast_at else replies.get(timeout=5.0)
                    reply = wire.decode(data, wire.CloudReply)
                except (queue.Empty, TimeoutError):
                    return None
                if reply.req == msg.req:
                    return reply.body

        # make sure both rows exist so reads return rows
        for a in (agent, j):
            row = CloudRow(a, 0.0, (1.0, 0.0), 1.0, 0.0)
            list(s.get(wire.write_key(p, a), payload=wire.encode(row), timeout=5.0))
        k = 0
        t_end = time.perf_counter() + duration
        tau = 1.0
        while (count and k < count) or (not count and time.perf_counter() < t_end):
            t0 = time.perf_counter()
            row = CloudRow(agent, tau, (1.0, 0.0), 1.0, tau + 0.5)
            if access in ("channel", "datagram"):
                number += 2
                ok = isinstance(channel(wire.RowRequest(number - 1, j)), CloudRow)
                ok = isinstance(channel(wire.RowUpload(number, row)), wire.WriteAck) and ok
            else:
                got = list(s.get(wire.row_selector(p, j, reader=agent), timeout=5.0))
                acks = list(s.get(wire.write_key(p, agent), payload=wire.encode(row), timeout=5.0))
                ok = bool(got) and bool(acks)
            rtts.append(time.perf_counter() - t0)
            if not ok:
                out.put(("error", agent, "no reply"))
                return
            tau += 1e-3
            k += 1
        sub.undeclare()
    out.put(("ok", agent, rtts))


def _start_router(sup: Supervisor, router: str, tmp: Path) -> None:
    """The Zenoh router of a bench, listening on ``router``; returns once it is ready."""
    sup.start(
        "router",
        ["deploy.launch.router", "--listen", router, "--ready-file", str(tmp / "router.ready")],
    )
    sup.children["router"].wait_ready(ready_file(tmp / "router.ready"), 20)


def _start_cloud(
    sup: Supervisor, tmp: Path, fleet: str, n: int, router: str, durability: str,
    listen: str | None, fast: bool = False,
) -> tuple[str, int] | None:
    """The cloud of a bench (``n`` rows, its SQLite file in ``tmp``, connected to ``router``,
    serving the access channel on ``listen`` when given, and as datagrams with ``fast``);
    returns once it is ready, with its datagram address (None without ``fast``)."""
    sup.start(
        "cloud",
        [
            "cloud", "--fleet", fleet, "--n", str(n), "--db", str(tmp / "cloud.sqlite"),
            "--connect", router, "--durability", durability,
            *(["--access-listen", listen] if listen else []),
            *(["--fast-host", "127.0.0.1"] if fast else []),
            "--ready-file", str(tmp / "cloud.ready"),
        ],
    )
    sup.children["cloud"].wait_ready(ready_file(tmp / "cloud.ready"), 20)
    at = json.loads((tmp / "cloud.ready").read_text()).get("fast")
    return None if at is None else (str(at[0]), int(at[1]))


def _bare_cloud(router: str, fleet: str, listen: str | None, ready: Any, stop: Any) -> None:
    """The transport floor's server: queryables on the cloud's keys, and a subscriber on its
    access channel, that answer in Zenoh's own callback thread with constant replies (a stored
    row, an ack) -- no validation, no store, no hand-off.  What is left of an access against
    it is zenoh-python and the router.  With ``listen`` the server is itself a router
    listening there (clients connect to it directly)."""
    import json

    import zenoh

    p = wire.prefix(fleet)
    row = wire.encode(CloudRow(1, 1.0, (1.0, 0.0), 1.0, 1.5))
    ack = wire.encode(wire.WriteAck(1, 1.0, True, ""))
    # what the channel's replies weigh: the same row and ack inside a CloudReply
    on_channel = {
        "row_request": wire.encode(wire.CloudReply(1, CloudRow(1, 1.0, (1.0, 0.0), 1.0, 1.5))),
        "row_upload": wire.encode(wire.CloudReply(1, wire.WriteAck(1, 1.0, True, ""))),
    }

    def answer(payload: bytes) -> Any:
        def on_query(query: Any) -> None:
            with query:
                query.reply(query.key_expr, payload)

        return zenoh.handlers.Callback(on_query, indirect=False)

    conf = client_config([router])
    if listen is not None:
        conf.insert_json5("mode", json.dumps("router"))
        conf.insert_json5("listen/endpoints", json.dumps([listen]))
    with open_session(conf, 10.0) as s:
        publishers: dict[str, Any] = {}

        def on_request(sample: Any) -> None:
            # the request number must be echoed: read it (msgpack only, no validation)
            msg = msgpack.unpackb(sample.payload.to_bytes())
            key = str(sample.key_expr).replace("/cloud/req/", "/cloud/rep/")
            pub = publishers.get(key) or publishers.setdefault(key, s.declare_publisher(key))
            reply = msgpack.unpackb(on_channel[msg["k"]])
            reply["req"] = msg["req"]
            pub.put(msgpack.packb(reply))

        entities = [
            s.declare_queryable(wire.row_key(p, "*"), answer(row), complete=True),
            s.declare_queryable(wire.write_key(p, "*"), answer(ack), complete=True),
            s.declare_subscriber(
                wire.request_key(p, "*"), zenoh.handlers.Callback(on_request, indirect=False)
            ),
        ]
        ready.set()
        stop.wait(300)
        for e in entities:
            e.undeclare()


def _accesses(
    router: str,
    fleet: str,
    n: int,
    samples: int,
    clients: int,
    duration: float,
    between: Callable[[], None] = lambda: None,
    access: str = "channel",
    channel_at: str | None = None,
    fast_at: tuple[str, int] | None = None,
) -> tuple[list[float], list[float], int]:
    """Run the access clients against whatever serves ``fleet`` behind ``router``: one client
    alone for ``samples`` accesses (latency), then (after calling ``between``) ``clients`` at
    once for ``duration`` s.  Returns (latency RTTs, concurrent RTTs, concurrent accesses)."""
    ctx = mp.get_context("spawn")
    q = ctx.Queue()
    pr = ctx.Process(
        target=_client,
        args=(router, fleet, 1, n, samples, 0.0, q, access, channel_at, fast_at),
    )
    pr.start()
    kind, _, rtts = q.get(timeout=120)
    pr.join(10)
    if kind != "ok":
        raise RuntimeError(f"latency client failed: {rtts}")
    between()
    procs = [
        ctx.Process(target=_client,
                    args=(router, fleet, a, n, 0, duration, q, access, channel_at, fast_at))
        for a in range(1, clients + 1)
    ]
    for pr in procs:
        pr.start()
    results = [q.get(timeout=120) for _ in procs]
    for pr in procs:
        pr.join(10)
    conc = [x for r in results if r[0] == "ok" for x in r[2]]
    return rtts, conc, len(conc)


def transport_floor(
    samples: int = 3000,
    clients: int = 4,
    duration: float = 3.0,
    direct: bool = False,
    access: str = "channel",
) -> dict[str, Any]:
    """The same accesses, the same router and clients, against :func:`_bare_cloud`: the part
    of the access round trip and of the cloud's CPU that is Zenoh's and not ours.  ``direct``:
    the clients connect to the server itself (in router mode), not through the router."""
    import psutil

    router = f"tcp/127.0.0.1:{free_port()}"
    listen = f"tcp/127.0.0.1:{free_port()}" if direct else None
    fleet, n = "bench", max(clients, 2)
    ctx = mp.get_context("spawn")
    with tempfile.TemporaryDirectory() as tmp, Supervisor(Path(tmp) / "logs") as sup:
        t = Path(tmp)
        _start_router(sup, router, t)
        ready, stop = ctx.Event(), ctx.Event()
        server = ctx.Process(target=_bare_cloud, args=(router, fleet, listen, ready, stop))
        server.start()
        try:
            deadline = time.monotonic() + 30
            while not ready.wait(0.1):
                if not server.is_alive() or time.monotonic() > deadline:
                    raise RuntimeError("transport floor: the bare server did not start")
            proc = psutil.Process(server.pid)
            cpu0 = [0.0]

            def mark() -> None:
                cpu0[0] = sum(proc.cpu_times()[:2])

            to = listen or router
            rtts, conc, total = _accesses(to, fleet, n, samples, clients, duration, mark, access)
            cpu = sum(proc.cpu_times()[:2]) - cpu0[0]
        finally:
            stop.set()
            server.join(10)
            if server.is_alive():
                server.kill()
    return {
        "direct": direct,
        "access": access,
        "access_rtt_p50_ms": 1e3 * _pct(rtts, 0.5),
        "access_rtt_p99_ms": 1e3 * _pct(rtts, 0.99),
        "throughput_clients": clients,
        "throughput_accesses_per_s": total / duration,
        "throughput_rtt_p99_ms": 1e3 * _pct(conc, 0.99),
        "server_cpu_per_access_us": 1e6 * cpu / max(total, 1),
    }


def isolation(
    samples: int = 3000,
    clients: int = 4,
    duration: float = 3.0,
    durability: str = "process",
    access: str = "channel",
    direct: bool = True,
) -> dict[str, Any]:
    """Router and cloud alone: one client's access round trips, then ``clients`` at once.
    ``direct``: the cloud serves the access channel on its direct link (``cloud.listen``, as
    the agents use it by default), otherwise through the router.  ``access = "datagram"``:
    the channel as UDP datagrams (the fast path, ``fastpath.cloud``)."""
    router = f"tcp/127.0.0.1:{free_port()}"
    listen = f"tcp/127.0.0.1:{free_port()}" if direct and access == "channel" else None
    fast = access == "datagram"
    fleet = "bench"
    n = max(clients, 2)
    with tempfile.TemporaryDirectory() as tmp, Supervisor(Path(tmp) / "logs") as sup:
        t = Path(tmp)
        _start_router(sup, router, t)
        fast_at = _start_cloud(sup, t, fleet, n, router, durability, listen, fast)
        usage0: dict[str, float] = {}

        def mark() -> None:  # CPU counted over the throughput phase only
            for name in ("cloud", "router"):
                usage0[name] = sup.children[name].resource_usage().cpu_s

        rtts, conc, total = _accesses(
            router, fleet, n, samples, clients, duration, mark, access, listen, fast_at
        )
        cloud_usage = sup.children["cloud"].resource_usage()
        router_cpu = sup.children["router"].resource_usage().cpu_s - usage0["router"]
        cloud_cpu = cloud_usage.cpu_s - usage0["cloud"]
    return {
        "access": access,
        "direct_link": listen is not None or fast,
        "durability": durability,
        "samples": len(rtts),
        "access_rtt_p50_ms": 1e3 * _pct(rtts, 0.5),
        "access_rtt_p99_ms": 1e3 * _pct(rtts, 0.99),
        "access_rtt_max_ms": 1e3 * max(rtts),
        "throughput_clients": clients,
        "throughput_accesses_per_s": total / duration,
        "throughput_rtt_p50_ms": 1e3 * _pct(conc, 0.5),
        "throughput_rtt_p99_ms": 1e3 * _pct(conc, 0.99),
        "cloud_cpu_s": cloud_usage.cpu_s,
        # the cloud's own cost: CPU per access while the clients hammer it, and what one core
        # given to the cloud alone would sustain at that cost (the clients and the router
        # share the same two cores in this measurement)
        "throughput_cloud_cpu_pct": 100.0 * cloud_cpu / duration,
        "throughput_router_cpu_pct": 100.0 * router_cpu / duration,
        "cloud_cpu_per_access_us": 1e6 * cloud_cpu / max(total, 1),
        "cloud_capacity_per_core_accesses_per_s": total / cloud_cpu if cloud_cpu > 0 else None,
        "targets": {"p50_ms": 0.5, "p99_ms": 2.0, "accesses_per_s": 5000},
    }


def fleet_run(
    n: int,
    duration: float,
    out_dir: Path,
    extra: dict[str, str] | None = None,
    recording: bool = False,
) -> dict[str, Any]:
    """A fleet of ``n`` flying for ``duration`` s on loopback (``extra``: more overrides;
    ``recording``: every process logs to the run's rerun recording, as ``circumnav up``
    does by default)."""
    from deploy.launch.up import Fleet

    overrides = {
        **loopback_overrides(n, f"bench{n}"),
        **(extra or {}),
        "fleet.kappa": "1.0",
        "fleet.alpha": "0.5",
        "initial.radius_min": "1.0",
        "initial.radius_max": "1.5",
    }
    cfg = load_config(None, overrides)
    ctx = mp.get_context("spawn")
    q = ctx.Queue()
    with Fleet(cfg, out_dir / f"fleet{n}", recording=recording) as fleet:
        # the machine's own wake-up floor while the fleet flies (one more sleeping process)
        probe = ctx.Process(target=_floor_proc, args=(duration, q), daemon=True)
        probe.start()
        t_end = time.monotonic() + duration
        t_mark = time.monotonic() + min(5.0, duration / 4)  # the steady flight, without start-up
        cpu0: dict[str, float] | None = None
        while time.monotonic() < t_end:
            fleet.pump(1.0)
            fleet.sample_usage()
            if cpu0 is None and time.monotonic() >= t_mark:
                cpu0, t0 = _cpu_s(fleet.usage), time.monotonic()
        if cpu0 is None:
            cpu0, t0 = _cpu_s(fleet.usage), time.monotonic()
        fleet.sample_usage()
        cpu1, window = _cpu_s(fleet.usage), max(time.monotonic() - t0, 1e-9)
        floor = q.get(timeout=60)
        probe.join(10)
        codes = fleet.stop()
        m = fleet.metrics(codes)
    rtt50, rtt99, pooled, lat, early = [], [], [], {}, {}
    for name, pm in m["processes"].items():
        if name.startswith("agent-"):
            rtt50.append(pm.get("access_rtt_p50_s", math.nan))
            rtt99.append(pm.get("access_rtt_p99_s", math.nan))
            pooled += [r for r in pm.get("access_rtts_s", []) if r is not None]
        if name.startswith("radio"):
            lat = pm.get("latency", pm.get("pose_to_setpoint", {}))  # from the start (t = 0)
            early = pm.get("latency_before_start", {})
    usage = m["resources"]
    agents_cpu = [u["cpu_s"] for k, u in usage.items() if k.startswith("agent-")]
    agents_rss = [u["rss_max_bytes"] for k, u in usage.items() if k.startswith("agent-")]
    return {
        "n": n,
        "duration_s": duration,
        "access_rtt_p50_ms_median_over_agents": 1e3 * statistics.median(rtt50) if rtt50 else None,
        "access_rtt_p99_ms_worst_agent": 1e3 * max(rtt99) if rtt99 else None,
        # every access of the fleet together: an agent makes ~1.4 accesses/s, so one agent's
        # p99 over a 30 s flight is its single slowest access
        "access_rtt_fleet_ms": _quantiles_ms(pooled),
        "pose_to_setpoint": lat,
        "pose_to_setpoint_before_start": early,
        "machine_floor": floor,
        "cpu_s": {k: u["cpu_s"] for k, u in usage.items() if not k.startswith("agent-")},
        "agent_cpu_s_mean": statistics.mean(agents_cpu) if agents_cpu else None,
        "agent_rss_mb_mean": statistics.mean(agents_rss) / 2**20 if agents_rss else None,
        "rss_mb": {
            k: u["rss_max_bytes"] / 2**20 for k, u in usage.items() if not k.startswith("agent-")
        },
        "flight_cores": _cores(cpu0, cpu1, window),
        "exit_codes_nonzero": {k: v for k, v in codes.items() if v not in (0, None)},
    }


def _cpu_s(usage: dict[str, dict[str, Any]]) -> dict[str, float]:
    """CPU time [s] of every process as of the fleet's last ``sample_usage``."""
    return {name: u["cpu_s"] for name, u in usage.items()}


def _cores(cpu0: dict[str, float], cpu1: dict[str, float], window: float) -> dict[str, float]:
    """Cores used [CPU s per s] over ``window`` s between two :func:`_cpu_s` readings: each
    role's, the agents' total and mean, and everything's."""
    used = {k: (cpu1[k] - cpu0[k]) / window for k in cpu0.keys() & cpu1.keys()}
    agents = [v for k, v in used.items() if k.startswith("agent-")]
    out = {k: v for k, v in sorted(used.items()) if not k.startswith("agent-")}
    out["agents_total"] = sum(agents)
    out["agent_mean"] = statistics.mean(agents) if agents else math.nan
    out["all"] = sum(used.values())
    return out


def _latency_ms(lat: dict[str, Any]) -> str:
    """A radio's latency summary [s] as one line [ms]: the whole flight's p50 / p99 / max."""
    if not lat.get("count"):
        return "no samples"

    def ms(key: str) -> str:
        v = lat.get(key)
        return "-" if v is None else f"{1e3 * v:.2f}"

    return (f"p50 {ms('run_p50_s')} / p99 {ms('run_p99_s')} / max {ms('max_s')} ms over "
            f"{lat['count']} setpoints")


def _ms(x: float | None) -> str:
    return "n/a" if x is None or math.isnan(x) else f"{x:.2f}"


def _ci_ms(q: dict[str, Any]) -> str:
    """A pooled p99's 95 % interval as printed: ``[low, high]`` ms, ``?`` for an open end."""
    ends = q.get("p99_ci95") or [None, None]
    return "[" + ", ".join("?" if e is None else f"{e:.2f}" for e in ends) + "] ms"


def main(
    out: Path, sizes: list[int], duration: float, access_duration: float = 90.0
) -> dict[str, Any]:
    """Everything ``circumnav bench runtime`` measures; fleets fly ``duration`` s, the
    smallest (twice: without and with the recording) at least ``access_duration`` s, so that
    its pooled accesses can bound their p99 (>= 367 of them, :func:`quantile_ci`)."""
    floor = machine_floor(10.0)
    print(
        f"machine floor (idle, 10 s of 1 ms sleeps): oversleep p99 {floor['oversleep_p99_ms']:.2f} "
        f"ms, max {floor['oversleep_max_ms']:.1f} ms, {floor['stalls_over_10ms']} stalls > 10 ms "
        f"({floor['time_in_stalls_over_10ms_pct']:.2f} % of the time); an event at a random "
        f"instant waits up to {floor['random_wait_p99_ms']:.2f} ms (p99)"
    )
    res: dict[str, Any] = {"machine_floor_idle": floor}
    # what agents do by default (the channel on the direct link), then the same channel
    # through the router, then Zenoh's storage semantics (two gets through the router), then
    # the channel as datagrams (what agents do on the fast path)
    variants = [("channel", True), ("channel", False), ("queries", False), ("datagram", True)]
    res["isolation_variants"] = [isolation(access=a, direct=d) for a, d in variants]
    res["isolation"] = res["isolation_variants"][0]
    res["isolation_fastpath"] = res["isolation_variants"][-1]
    for iso in res["isolation_variants"]:
        how = ("UDP, the fast path" if iso["access"] == "datagram"
               else "direct link" if iso["direct_link"] else "via the router")
        print(
            f"isolation ({iso['access']}, {how}): access (download + acked upload) p50 "
            f"{iso['access_rtt_p50_ms']:.3f} ms, p99 {iso['access_rtt_p99_ms']:.3f} ms; "
            f"{iso['throughput_accesses_per_s']:.0f} accesses/s with "
            f"{iso['throughput_clients']} clients (cloud CPU "
            f"{iso['throughput_cloud_cpu_pct']:.0f} %, "
            f"router {iso['throughput_router_cpu_pct']:.0f} %; "
            f"{iso['cloud_cpu_per_access_us']:.0f} us of cloud CPU per access: "
            f"{iso['cloud_capacity_per_core_accesses_per_s'] or 0:.0f} accesses/s per core)"
        )
    from deploy.bench.capacity import sweep

    res["capacity"] = sweep()
    for run in res["capacity"]["runs"]:
        print(
            f"capacity ({run['load_processes']} load processes x "
            f"{run['agents_in_flight'] // run['load_processes']} agents in flight on the direct "
            f"link): {run['accesses_per_s']:.0f} accesses/s, access p50 "
            f"{run['access_rtt_p50_ms']:.2f} ms, p99 {run['access_rtt_p99_ms']:.1f} ms under "
            f"that load; {run['cloud_cpu_per_access_us']:.0f} us of cloud CPU per access; CPU % "
            f"{run['cpu_pct']}; {run['error_count']} errors"
        )
    print(f"capacity: the cloud sustained {res['capacity']['best']['accesses_per_s']:.0f} "
          f"accesses/s at most (target 5,000)")
    res["transport_floor"] = [
        transport_floor(direct=True),
        transport_floor(),
        transport_floor(access="queries"),
    ]
    for bare in res["transport_floor"]:
        print(
            f"transport floor ({bare['access']}, "
            f"{'straight to the server' if bare['direct'] else 'via the router'}; the same "
            f"clients against a server answering constant replies in Zenoh's callback): "
            f"access p50 {bare['access_rtt_p50_ms']:.3f} ms, p99 "
            f"{bare['access_rtt_p99_ms']:.3f} ms; {bare['throughput_accesses_per_s']:.0f} "
            f"accesses/s; {bare['server_cpu_per_access_us']:.0f} us of server CPU per access"
        )
    from deploy.bench.fleet_floor import describe, fleet_floor

    res["fleet"], res["fleet_floor"] = [], []
    with tempfile.TemporaryDirectory() as tmp:
        for n in sizes:
            # the same pose -> command chain with bare echo agents first: what the machine
            # and the transport allow before any of our work
            res["fleet_floor"].append(fleet_floor(n, min(duration, 10.0)))
            print(describe(res["fleet_floor"][-1]))
            flight = max(duration, access_duration) if n == min(sizes) else duration
            r = fleet_run(n, flight, Path(tmp))
            res["fleet"].append(r)
            print(
                f"fleet N={n} ({flight:g} s): access p50 "
                f"{_ms(r['access_rtt_p50_ms_median_over_agents'])} ms, p99 "
                f"{_ms(r['access_rtt_p99_ms_worst_agent'])} ms (worst agent), all "
                f"{r['access_rtt_fleet_ms']['n']} accesses p50 "
                f"{r['access_rtt_fleet_ms']['p50']:.2f} / p99 "
                f"{r['access_rtt_fleet_ms']['p99']:.2f} ms (95 % interval "
                f"{_ci_ms(r['access_rtt_fleet_ms'])}); pose->setpoint "
                f"{_latency_ms(r['pose_to_setpoint'])}; agent CPU {r['agent_cpu_s_mean']} s, "
                f"RSS {r['agent_rss_mb_mean']} MB; machine floor meanwhile: random-instant "
                f"wait p99 {r['machine_floor']['random_wait_p99_ms']:.2f} ms, "
                f"{r['machine_floor']['stalls_over_10ms']} stalls > 10 ms; cores in flight: "
                + ", ".join(f"{k} {v:.2f}" for k, v in r["flight_cores"].items())
            )
        if sizes:  # the smallest fleet again, recording as circumnav up does by default
            n = min(sizes)
            flight = max(duration, access_duration)
            r = fleet_run(n, flight, Path(tmp) / "recorded", recording=True)
            res["fleet_recorded"] = r
            print(
                f"fleet N={n} ({flight:g} s) with the rerun recording on: all "
                f"{r['access_rtt_fleet_ms']['n']} accesses p50 "
                f"{r['access_rtt_fleet_ms']['p50']:.2f} / p99 "
                f"{r['access_rtt_fleet_ms']['p99']:.2f} ms (95 % interval "
                f"{_ci_ms(r['access_rtt_fleet_ms'])}); pose->setpoint "
                f"{_latency_ms(r['pose_to_setpoint'])}; cores in flight: "
                + ", ".join(f"{k} {v:.2f}" for k, v in r["flight_cores"].items())
            )
        if sizes and max(sizes) > min(sizes):  # the largest with agents at half the mocap
            n = max(sizes)
            thin = {"rates.agent_pose_hz": "50", "rates.control_hz": "25"}
            r = fleet_run(n, duration, Path(tmp) / "thin", thin)
            res["fleet_half_pose_rate"] = r
            print(
                f"fleet N={n} ({duration:g} s) with each agent taking every other mocap frame "
                f"(rates.agent_pose_hz = 50): pose->setpoint {_latency_ms(r['pose_to_setpoint'])}"
                "; cores in flight: "
                + ", ".join(f"{k} {v:.2f}" for k, v in r["flight_cores"].items())
            )
        res["fleet_fastpath"] = []
        for n in sizes:  # the same fleets, poses, commands and accesses as datagrams
            flight = max(duration, access_duration) if n == min(sizes) else duration
            r = fleet_run(n, flight, Path(tmp) / "fast", {"fastpath.enabled": "true"})
            res["fleet_fastpath"].append(r)
            print(
                f"fleet N={n} ({flight:g} s) on the fast path (fastpath.enabled: poses, "
                f"commands and cloud accesses as UDP datagrams): all "
                f"{r['access_rtt_fleet_ms']['n']} accesses p50 "
                f"{r['access_rtt_fleet_ms']['p50']:.2f} / p99 "
                f"{r['access_rtt_fleet_ms']['p99']:.2f} ms (95 % interval "
                f"{_ci_ms(r['access_rtt_fleet_ms'])}); pose->setpoint "
                f"{_latency_ms(r['pose_to_setpoint'])}; cores in flight: "
                + ", ".join(f"{k} {v:.2f}" for k, v in r["flight_cores"].items())
            )
        if sizes:  # the largest on the fast path with its agents at a quarter of the mocap
            n = max(sizes)
            quarter = {"fastpath.enabled": "true", "rates.agent_pose_hz": "25",
                       "rates.control_hz": "20"}
            r = fleet_run(n, duration, Path(tmp) / "fast25", quarter)
            res["fleet_fastpath_quarter_pose_rate"] = r
            print(
                f"fleet N={n} ({duration:g} s) on the fast path with each agent taking every "
                f"fourth mocap frame (rates.agent_pose_hz = 25): pose->setpoint "
                f"{_latency_ms(r['pose_to_setpoint'])}; cores in flight: "
                + ", ".join(f"{k} {v:.2f}" for k, v in r["flight_cores"].items())
            )
        if sizes:  # the largest fleet's floor with the echoes answering in Zenoh's callback
            res["fleet_floor_in_callback"] = fleet_floor(
                max(sizes), min(duration, 10.0), in_callback=True
            )
            print(describe(res["fleet_floor_in_callback"]))
        if sizes and max(sizes) > min(sizes):  # the floor of the fleet at half the mocap
            res["fleet_floor_half_pose_rate"] = fleet_floor(
                max(sizes), min(duration, 10.0), hz=50.0
            )
            print(describe(res["fleet_floor_half_pose_rate"]))
    # the same chain with no Zenoh at all, and what one wake-up of a thread costs here
    from deploy.bench.udp_floor import udp_fleet_floor, wake_cost

    res["wake_cost"] = wake_cost()
    print(f"one timed wake-up of a sleeping thread (1 ms sleeps, 2 s): "
          f"{res['wake_cost']['cpu_per_wake_us']:.0f} us of CPU")
    if sizes:
        u = udp_fleet_floor(max(sizes), min(duration, 10.0))
        res["udp_fleet_floor"] = u
        print(
            f"UDP floor N={u['n']} (the chain on bare UDP sockets, {u['hz']:.0f} poses/s each): "
            f"pose -> command p50 {u['pose_to_command_p50_ms']:.2f} / p99 "
            f"{u['pose_to_command_p99_ms']:.2f} ms over {u['commands']} commands (of "
            f"{u['commands_expected']}); cores: all {u['cores']['all']:.2f}, echoes "
            f"{u['cores']['echoes_total']:.2f} ({u['echo_cpu_per_pose_us']:.0f} us per pose)"
        )
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(res, indent=2, default=str))
    print(f"wrote {out}")
    return res

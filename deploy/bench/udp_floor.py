"""The fleet's pose → command chain on bare UDP sockets: what the transport itself costs.

:mod:`deploy.bench.fleet_floor` measures the chain world → router → agent → router → radio on
Zenoh with nothing of ours in it. This runs the same shape with no Zenoh at all: a **mocap**
process sends each of n **echo** processes a 48-byte datagram (its send time first) at
``hz``; each echo sends the datagram back to one **sink** at once, which records its age.
Plain blocking ``recv``/``sendto`` in Python, loopback, one socket per process: the least a
Python process per agent can spend on a pose in and a command out.

Beside it, :func:`wake_cost` is the CPU one timed wake-up of a sleeping Python thread costs
on this machine (a 1 ms ``sleep`` repeated): on a virtual machine the wake-ups, not the
work, are most of what a process that handles 50-100 small messages a second spends.

Side by side with the Zenoh floor, the two say how much of an agent's CPU per pose is the
transport's and how much is the wake-ups' that any transport needs.
"""

from __future__ import annotations

import multiprocessing as mp
import socket
import struct
import time
from typing import Any, Final

from deploy.base.ports import free_port
from deploy.bench.fleet_floor import READY_TIMEOUT_S, _await, stop_all
from deploy.bench.runtime import _pct

DATAGRAM: Final = 48
_STAMP = struct.Struct("<d")


def _echo(port: int, sink: int, ready: Any, stop: Any) -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", port))
        s.settimeout(0.5)
        ready.put(port)
        out = ("127.0.0.1", sink)
        while not stop.is_set():
            try:
                data = s.recv(DATAGRAM)
            except TimeoutError:
                continue
            s.sendto(data, out)


def _sink(port: int, duration: float, ready: Any, events: Any, stop: Any) -> None:
    ages: list[float] = []
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", port))
        s.settimeout(0.5)
        ready.put(port)
        first = None
        while not stop.is_set():
            try:
                data = s.recv(DATAGRAM)
            except TimeoutError:
                continue
            now = time.time()
            if first is None:
                first = now
                events.put(("recording", None))
            if now - first > duration:
                break
            ages.append(now - _STAMP.unpack_from(data)[0])
    events.put(("done", ages))


def _mocap(ports: list[int], hz: float, stop: Any) -> None:
    pad = bytes(DATAGRAM - _STAMP.size)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        t0, k = time.monotonic(), 0
        while not stop.is_set():
            k += 1
            for port in ports:
                s.sendto(_STAMP.pack(time.time()) + pad, ("127.0.0.1", port))
            time.sleep(max(0.0, t0 + k / hz - time.monotonic()))


def udp_fleet_floor(n: int, duration: float = 10.0, hz: float = 100.0) -> dict[str, Any]:
    """The chain for ``n`` echo processes at ``hz`` poses/s on bare UDP; figures over
    ``duration`` s (latency percentiles [ms], CPU per process [cores])."""
    import psutil

    ctx = mp.get_context("spawn")
    stop, ready, events = ctx.Event(), ctx.Queue(), ctx.Queue()
    sink_port = free_port(socket.SOCK_DGRAM)
    ports = [free_port(socket.SOCK_DGRAM) for _ in range(n)]
    procs: dict[str, Any] = {
        "sink": ctx.Process(target=_sink, args=(sink_port, duration, ready, events, stop)),
        **{
            f"echo-{i}": ctx.Process(target=_echo, args=(port, sink_port, ready, stop))
            for i, port in enumerate(ports, start=1)
        },
    }
    try:
        for pr in procs.values():
            pr.start()
        _await(ready, len(procs), procs, READY_TIMEOUT_S)
        procs["mocap"] = ctx.Process(target=_mocap, args=(ports, hz, stop))
        procs["mocap"].start()
        _await(events, 1, procs)
        watched = {name: psutil.Process(pr.pid) for name, pr in procs.items()}
        cpu0 = {k: sum(p.cpu_times()[:2]) for k, p in watched.items()}
        t0 = time.monotonic()
        _, ages = _await(events, 1, procs, duration + 60.0)[0]
        window = time.monotonic() - t0
        cpu1 = {k: sum(p.cpu_times()[:2]) for k, p in watched.items()}
    finally:
        stop_all(stop, procs, 5.0)
    cores = {k: (cpu1[k] - cpu0[k]) / window for k in cpu0}
    echoes = sum(v for k, v in cores.items() if k.startswith("echo-"))
    ages_ms = sorted(a * 1e3 for a in ages)
    return {
        "n": n,
        "hz": hz,
        "duration_s": duration,
        "commands": len(ages),
        "commands_expected": round(n * hz * duration),
        "pose_to_command_p50_ms": _pct(ages_ms, 0.5),
        "pose_to_command_p99_ms": _pct(ages_ms, 0.99),
        "cores": {
            "mocap": cores["mocap"],
            "sink": cores["sink"],
            "echoes_total": echoes,
            "echo_mean": echoes / n,
            "all": sum(cores.values()),
        },
        "echo_cpu_per_pose_us": echoes / n / hz * 1e6,
    }


def wake_cost(duration: float = 2.0, period: float = 1e-3) -> dict[str, float]:
    """CPU [µs] one timed wake-up of a sleeping thread costs: ``period`` sleeps for
    ``duration`` s, the process's CPU time over them divided by their number."""
    c0, t_end, wakes = time.process_time(), time.monotonic() + duration, 0
    while time.monotonic() < t_end:
        time.sleep(period)
        wakes += 1
    return {"wakes": wakes, "cpu_per_wake_us": (time.process_time() - c0) / wakes * 1e6}

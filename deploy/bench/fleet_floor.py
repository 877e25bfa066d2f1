"""The fleet's transport floor: a fleet's pose → command chain with none of our work in it.

What ``circumnav bench runtime`` measures as pose → setpoint in a fleet of n agent processes
goes world → router → agent → router → radio. This runs the same chain on the same transport
with everything else taken out:

* a **mocap** process publishes a :class:`~deploy.base.wire.Pose` for each of n vehicles on
  ``pose_key(p, i)`` at ``hz`` (an absolute schedule, stamped with the fleet clock);
* n **echo agent** processes each do what an agent's process does with a pose and nothing
  more: a direct Zenoh callback enqueues it in the process's
  :class:`~deploy.base.inbox.Inbox`, the process's loop takes the newest pose waiting,
  encodes a :class:`~deploy.base.wire.VelocityCommand` carrying the pose's stamp (``pose_t``)
  and publishes it on ``cmd_key(p, i)`` -- no controller, no cloud, no bearing, no statuses,
  no telemetry;
  (with ``in_callback`` the echo answers in the callback itself: no hand-over to a loop, and
  no coalescing either, which our agents need when the machine falls behind);
* one **sink** (the radio's place) takes every command in its callback and records its age,
  ``now - pose_t``: the floor of the radio's pose → setpoint latency.

All of them are client sessions of one router (:mod:`deploy.launch.router`), configured as the
fleet's processes are (:func:`deploy.base.session.client_config`), on loopback; the pose and
command publishers are declared with ``qos`` (:mod:`deploy.base.qos`), Zenoh's own latency
controls as the fleet's processes declare theirs. The sink counts only once every agent's
commands have arrived; then it records for ``duration`` seconds, and the CPU of every process
over that window is read from ``/proc`` (psutil).

A fleet whose floor already misses a latency target cannot meet it by any change to our
processes: the chain's processes need that CPU before any of our work is added.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import tempfile
import time
from dataclasses import asdict
from pathlib import Path
from typing import Any, Final

from deploy.base import wire, zenoh_runtime
from deploy.base.config import QosSection
from deploy.base.inbox import Inbox
from deploy.base.ports import free_port
from deploy.base.qos import declare_publisher
from deploy.base.session import client_config, direct, open_session
from deploy.bench.common import READY_TIMEOUT_S, await_items, cores, pct, start_router, stop_all
from deploy.launch.supervise import Supervisor

FLEET: Final = "floor"


def _clock(epoch: float) -> float:
    return time.time() - epoch


def _use_runtime(shape: str) -> None:
    """This process's Zenoh threads: ``shape`` of ``zenoh.runtime``, whatever the parent's
    environment says (a spawned process inherits it)."""
    spec = zenoh_runtime.SHAPES[shape]
    if spec is None:
        os.environ.pop(zenoh_runtime.ENV, None)
    else:
        os.environ[zenoh_runtime.ENV] = spec
    zenoh_runtime.select(shape)


def _mocap(
    router: str, n: int, hz: float, epoch: float, stop: Any, qos: QosSection, runtime: str
) -> None:
    """Every vehicle's pose at ``hz`` on its own key, until ``stop``."""
    _use_runtime(runtime)
    p = wire.prefix(FLEET)
    with open_session(client_config([router]), 10.0) as s:
        pubs = [declare_publisher(s, wire.pose_key(p, i), "pose", qos) for i in range(1, n + 1)]
        t0, k = time.monotonic(), 0
        while not stop.is_set():
            k += 1
            t = _clock(epoch)
            for i, pub in enumerate(pubs, start=1):
                pub.put(wire.encode(wire.Pose(i, t, float(i), 0.0, 1.0, k)))
            time.sleep(max(0.0, t0 + k / hz - time.monotonic()))
        for pub in pubs:
            pub.undeclare()


def _echo(router: str, i: int, epoch: float, ready: Any, stop: Any, qos: QosSection,
          runtime: str, in_callback: bool = False) -> None:
    """Agent ``i`` with nothing but the pose → command step of its process loop, or with
    ``in_callback`` of Zenoh's callback (no hand-over to a loop)."""
    _use_runtime(runtime)
    p = wire.prefix(FLEET)
    inbox = Inbox()
    seq = [0]

    def answer(sample: Any) -> None:
        pose = wire.decode(sample.payload.to_bytes(), wire.Pose)
        seq[0] += 1
        now = _clock(epoch)
        pub.put(wire.encode(wire.VelocityCommand(i, now, 0.0, 0.0, 0.0, seq[0], pose.t)))

    with open_session(client_config([router]), 10.0) as s:
        pub = declare_publisher(s, wire.cmd_key(p, i), "command", qos)
        sub = s.declare_subscriber(
            wire.pose_key(p, i), direct(answer if in_callback else inbox.sink("pose"))
        )
        ready.put(i)
        check = time.monotonic() + 0.5
        while True:
            inbox.wait(0.5)
            poses = inbox.drain(1024)
            if poses:  # the newest of what waited, as the agent's loop does
                answer(poses[-1][1])
            if time.monotonic() >= check:
                if stop.is_set():
                    break
                check = time.monotonic() + 0.5
        sub.undeclare()
        pub.undeclare()
    inbox.close()


def _sink(
    router: str, n: int, epoch: float, duration: float, ready: Any, events: Any, stop: Any,
    runtime: str,
) -> None:
    """The radio's place: every command's age on arrival, once all ``n`` agents are heard."""
    _use_runtime(runtime)
    p = wire.prefix(FLEET)
    heard: set[int] = set()
    ages: list[float] = []
    recording = [False]
    bad = [0]

    def on_cmd(sample: Any) -> None:
        try:
            cmd = wire.decode(sample.payload.to_bytes(), wire.VelocityCommand)
        except wire.WireError:
            bad[0] += 1
            return
        if recording[0]:
            ages.append(_clock(epoch) - cmd.pose_t)
        else:
            heard.add(cmd.agent)

    with open_session(client_config([router]), 10.0) as s:
        sub = s.declare_subscriber(wire.cmd_key(p, "*"), direct(on_cmd))
        ready.put(0)
        deadline = time.monotonic() + READY_TIMEOUT_S
        while len(heard) < n:
            if time.monotonic() > deadline or stop.is_set():
                events.put(("error", f"heard {len(heard)} of {n} agents"))
                sub.undeclare()
                return
            time.sleep(0.05)
        recording[0] = True
        events.put(("recording", None))
        time.sleep(duration)
        recording[0] = False
        sub.undeclare()
    events.put(("done", {"ages": ages, "bad": bad[0]}))


def fleet_floor(
    n: int, duration: float = 10.0, hz: float = 100.0, in_callback: bool = False,
    qos: QosSection | None = None, runtime: str = "single",
) -> dict[str, Any]:
    """Run the floor's chain for ``n`` agents at ``hz`` poses/s; figures over ``duration`` s.
    ``in_callback``: the echo agents answer in Zenoh's callback instead of their loop;
    ``qos``: the pose and command publishers' controls (default: the config's defaults);
    ``runtime``: every process's Zenoh threads (``zenoh.runtime``)."""
    import psutil

    qos = QosSection() if qos is None else qos
    if qos.express and runtime == "single":  # as the config refuses it
        raise ValueError('express needs runtime = "pools": Zenoh loses express messages '
                         'through a router when its runtimes share one thread')
    router = f"tcp/127.0.0.1:{free_port()}"
    ctx = mp.get_context("spawn")
    epoch = time.time()
    stop, ready, events = ctx.Event(), ctx.Queue(), ctx.Queue()
    procs: dict[str, Any] = {}
    with tempfile.TemporaryDirectory() as tmp, Supervisor(Path(tmp) / "logs") as sup:
        start_router(sup, router, Path(tmp), runtime)
        try:
            procs["sink"] = ctx.Process(
                target=_sink, args=(router, n, epoch, duration, ready, events, stop, runtime)
            )
            for i in range(1, n + 1):
                procs[f"agent-{i}"] = ctx.Process(
                    target=_echo, args=(router, i, epoch, ready, stop, qos, runtime, in_callback)
                )
            for pr in procs.values():
                pr.start()
            await_items(ready, len(procs), procs)  # every subscriber declared before a pose
            procs["mocap"] = ctx.Process(
                target=_mocap, args=(router, n, hz, epoch, stop, qos, runtime)
            )
            procs["mocap"].start()
            kind, info = await_items(events, 1, procs)[0]
            if kind != "recording":
                raise RuntimeError(f"fleet floor (n = {n}): {info}")
            watched = {name: psutil.Process(pr.pid) for name, pr in procs.items()}
            watched["router"] = psutil.Process(sup.children["router"].pid)
            cpu0 = {k: sum(w.cpu_times()[:2]) for k, w in watched.items()}
            t0 = time.monotonic()
            kind, info = await_items(events, 1, procs, timeout=duration + 60)[0]
            window = time.monotonic() - t0
            used = cores(cpu0, {k: sum(w.cpu_times()[:2]) for k, w in watched.items()}, window)
        finally:
            stop_all(stop, procs, 10.0)
    ages = info["ages"]
    return {
        "n": n,
        "hz": hz,
        "in_callback": in_callback,
        "qos": asdict(qos),
        "zenoh_runtime": runtime,
        "duration_s": duration,
        "commands": len(ages),
        "commands_expected": round(n * hz * duration),
        "undecodable": info["bad"],
        "pose_to_command_p50_ms": 1e3 * pct(ages, 0.5),
        "pose_to_command_p99_ms": 1e3 * pct(ages, 0.99),
        "pose_to_command_max_ms": 1e3 * max(ages) if ages else float("nan"),
        "cores": used,
    }


def describe(r: dict[str, Any]) -> str:
    """One line of a floor's figures."""
    c = r["cores"]
    where = "Zenoh's callback" if r.get("in_callback") else "their loop"
    express = "on" if r["qos"]["express"] else "off"
    return (
        f"fleet floor N={r['n']} (bare echo agents answering in {where}, "
        f"{r['hz']:.0f} poses/s each, express {express}, priority {r['qos']['priority']}, "
        f"Zenoh runtime {r['zenoh_runtime']}): pose -> "
        f"command p50 {r['pose_to_command_p50_ms']:.2f} / p99 {r['pose_to_command_p99_ms']:.2f}"
        f" / max {r['pose_to_command_max_ms']:.1f} ms over {r['commands']} commands (of "
        f"{r['commands_expected']} poses); cores: all {c['all']:.2f}, agents "
        f"{c['agents_total']:.2f} ({c['agent_mean']:.3f} each), router {c['router']:.2f}, "
        f"mocap {c['mocap']:.2f}, sink {c['sink']:.2f}"
    )

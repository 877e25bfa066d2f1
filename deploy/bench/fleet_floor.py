"""The fleet's transport floor: a fleet's pose → command chain with none of our work in it.

What ``circumnav bench runtime`` measures as pose → setpoint in a fleet of n agent processes
goes world → router → agent → router → radio. This runs the same chain on the same transport
with everything else taken out:

* a **mocap** process publishes a :class:`~deploy.base.wire.Pose` for each of n vehicles on
  ``pose_key(p, i)`` at ``hz`` (an absolute schedule, stamped with the fleet clock);
* n **echo agent** processes each do what an agent's process does with a pose and nothing
  more: a direct Zenoh callback decodes it and enqueues it, the process's loop takes the
  newest pose waiting, encodes a :class:`~deploy.base.wire.VelocityCommand` carrying the pose's
  stamp (``pose_t``) and publishes it on ``cmd_key(p, i)`` -- no controller, no cloud, no
  bearing, no statuses, no telemetry;
  (with ``in_callback`` the echo answers in the callback itself: no hand-over to a loop, and
  no coalescing either, which our agents need when the machine falls behind);
* one **sink** (the radio's place) takes every command in its callback and records its age,
  ``now - pose_t``: the floor of the radio's pose → setpoint latency.

All of them are client sessions of one router (:mod:`deploy.launch.router`), configured as the
fleet's processes are (:func:`deploy.base.session.client_config`), on loopback. The sink counts
only once every agent's commands have arrived; then it records for ``duration`` seconds, and
the CPU of every process over that window is read from ``/proc`` (psutil).

A fleet whose floor already misses a latency target cannot meet it by any change to our
processes: the chain's processes need that CPU before any of our work is added.
"""

from __future__ import annotations

import contextlib
import multiprocessing as mp
import queue
import tempfile
import time
from pathlib import Path
from typing import Any, Final

from deploy.base import wire
from deploy.base.ports import free_port
from deploy.base.session import client_config, direct, open_session
from deploy.bench.runtime import _cores, _pct, _start_router
from deploy.launch.supervise import Supervisor

FLEET: Final = "floor"
READY_TIMEOUT_S: Final = 120.0
"""Bound on every start-up wait (50 processes importing Zenoh on two cores take ~20 s)."""


def _clock(epoch: float) -> float:
    return time.time() - epoch


def _mocap(router: str, n: int, hz: float, epoch: float, stop: Any) -> None:
    """Every vehicle's pose at ``hz`` on its own key, until ``stop``."""
    p = wire.prefix(FLEET)
    with open_session(client_config([router]), 10.0) as s:
        pubs = [s.declare_publisher(wire.pose_key(p, i)) for i in range(1, n + 1)]
        t0, k = time.monotonic(), 0
        while not stop.is_set():
            k += 1
            t = _clock(epoch)
            for i, pub in enumerate(pubs, start=1):
                pub.put(wire.encode(wire.Pose(i, t, float(i), 0.0, 1.0, k)))
            time.sleep(max(0.0, t0 + k / hz - time.monotonic()))
        for pub in pubs:
            pub.undeclare()


def _echo(router: str, i: int, epoch: float, ready: Any, stop: Any,
          in_callback: bool = False) -> None:
    """Agent ``i`` with nothing but the pose → command step of its process loop, or with
    ``in_callback`` of Zenoh's callback (no hand-over to a loop thread)."""
    p = wire.prefix(FLEET)
    inbox: queue.SimpleQueue[wire.Pose] = queue.SimpleQueue()
    seq = [0]

    def on_pose(sample: Any) -> None:
        inbox.put(wire.decode(sample.payload.to_bytes(), wire.Pose))

    def answer(pose: wire.Pose) -> None:
        seq[0] += 1
        now = _clock(epoch)
        pub.put(wire.encode(wire.VelocityCommand(i, now, 0.0, 0.0, 0.0, seq[0], pose.t)))

    def on_pose_answer(sample: Any) -> None:
        answer(wire.decode(sample.payload.to_bytes(), wire.Pose))

    with open_session(client_config([router]), 10.0) as s:
        pub = s.declare_publisher(wire.cmd_key(p, i))
        sub = s.declare_subscriber(wire.pose_key(p, i),
                                   direct(on_pose_answer if in_callback else on_pose))
        ready.put(i)
        check = time.monotonic() + 0.5
        while True:
            try:
                pose = inbox.get(timeout=0.05)
            except queue.Empty:
                pose = None
            with contextlib.suppress(queue.Empty):
                while True:  # the newest of what waited, as the agent's loop does
                    pose = inbox.get_nowait()
            if pose is not None:
                answer(pose)
            if time.monotonic() >= check:
                if stop.is_set():
                    break
                check = time.monotonic() + 0.5
        sub.undeclare()
        pub.undeclare()


def _sink(
    router: str, n: int, epoch: float, duration: float, ready: Any, events: Any, stop: Any
) -> None:
    """The radio's place: every command's age on arrival, once all ``n`` agents are heard."""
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


def stop_all(stop: Any, procs: dict[str, Any], grace: float) -> None:
    """Set ``stop``, give every process ``grace`` seconds to end, kill the ones that do not."""
    stop.set()
    for pr in procs.values():
        pr.join(grace)
        if pr.is_alive():
            pr.kill()
            pr.join(5)


def _await(
    q: Any, count: int, procs: dict[str, Any], timeout: float = READY_TIMEOUT_S
) -> list[Any]:
    """``count`` items from ``q`` within ``timeout`` [s]; fails as soon as one of ``procs`` has
    died (a process that cannot start must not cost the whole timeout)."""
    got: list[Any] = []
    deadline = time.monotonic() + timeout
    while len(got) < count:
        try:
            got.append(q.get(timeout=0.5))
            continue
        except queue.Empty:
            pass
        dead = [k for k, pr in procs.items() if pr.exitcode is not None]
        if dead or time.monotonic() > deadline:
            why = f"{', '.join(dead)} exited" if dead else f"{timeout:.0f} s passed"
            raise RuntimeError(f"fleet floor: {len(got)} of {count} processes ready ({why})")
    return got


def fleet_floor(
    n: int, duration: float = 10.0, hz: float = 100.0, in_callback: bool = False
) -> dict[str, Any]:
    """Run the floor's chain for ``n`` agents at ``hz`` poses/s; figures over ``duration`` s.
    ``in_callback``: the echo agents answer in Zenoh's callback instead of their loop."""
    import psutil

    router = f"tcp/127.0.0.1:{free_port()}"
    ctx = mp.get_context("spawn")
    epoch = time.time()
    stop, ready, events = ctx.Event(), ctx.Queue(), ctx.Queue()
    procs: dict[str, Any] = {}
    with tempfile.TemporaryDirectory() as tmp, Supervisor(Path(tmp) / "logs") as sup:
        _start_router(sup, router, Path(tmp))
        try:
            procs["sink"] = ctx.Process(
                target=_sink, args=(router, n, epoch, duration, ready, events, stop)
            )
            for i in range(1, n + 1):
                procs[f"agent-{i}"] = ctx.Process(
                    target=_echo, args=(router, i, epoch, ready, stop, in_callback)
                )
            for pr in procs.values():
                pr.start()
            _await(ready, len(procs), procs)  # every subscriber declared before a pose
            procs["mocap"] = ctx.Process(target=_mocap, args=(router, n, hz, epoch, stop))
            procs["mocap"].start()
            kind, info = _await(events, 1, procs)[0]
            if kind != "recording":
                raise RuntimeError(f"fleet floor (n = {n}): {info}")
            watched = {name: psutil.Process(pr.pid) for name, pr in procs.items()}
            watched["router"] = psutil.Process(sup.children["router"].pid)
            cpu0 = {k: sum(w.cpu_times()[:2]) for k, w in watched.items()}
            t0 = time.monotonic()
            kind, info = _await(events, 1, procs, timeout=duration + 60)[0]
            window = time.monotonic() - t0
            cores = _cores(cpu0, {k: sum(w.cpu_times()[:2]) for k, w in watched.items()}, window)
        finally:
            stop_all(stop, procs, 10.0)
    ages = info["ages"]
    return {
        "n": n,
        "hz": hz,
        "in_callback": in_callback,
        "duration_s": duration,
        "commands": len(ages),
        "commands_expected": round(n * hz * duration),
        "undecodable": info["bad"],
        "pose_to_command_p50_ms": 1e3 * _pct(ages, 0.5),
        "pose_to_command_p99_ms": 1e3 * _pct(ages, 0.99),
        "pose_to_command_max_ms": 1e3 * max(ages) if ages else float("nan"),
        "cores": cores,
    }


def describe(r: dict[str, Any]) -> str:
    """One line of a floor's figures."""
    c = r["cores"]
    where = "Zenoh's callback" if r.get("in_callback") else "their loop"
    return (
        f"fleet floor N={r['n']} (bare echo agents answering in {where}, "
        f"{r['hz']:.0f} poses/s each): pose -> "
        f"command p50 {r['pose_to_command_p50_ms']:.2f} / p99 {r['pose_to_command_p99_ms']:.2f}"
        f" / max {r['pose_to_command_max_ms']:.1f} ms over {r['commands']} commands (of "
        f"{r['commands_expected']} poses); cores: all {c['all']:.2f}, agents "
        f"{c['agents_total']:.2f} ({c['agent_mean']:.3f} each), router {c['router']:.2f}, "
        f"mocap {c['mocap']:.2f}, sink {c['sink']:.2f}"
    )

"""The fleet's transport floor: a fleet's pose → command chain with none of our work in it.

The chain world → router → agent → router → radio on the same transport: a **mocap** process
publishes n poses at ``hz``; n **echo agents** answer the newest pose in their
:class:`~deploy.base.inbox.Inbox` (with ``in_callback``: in Zenoh's callback, not coalesced)
with a :class:`~deploy.base.wire.VelocityCommand` carrying its ``pose_t``; a **sink** in the
radio's place records each command's age.  A latency target the floor misses cannot be met by
any change to our processes.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import tempfile
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Final

from deploy.base import wire, zenoh_runtime
from deploy.base.config import QosSection
from deploy.base.inbox import Inbox
from deploy.base.qos import declare_publisher
from deploy.base.session import client_config, direct, open_session
from deploy.bench.common import (
    READY_TIMEOUT_S,
    await_items,
    cores,
    loopback,
    pct,
    start_router,
    stop_all,
)
from deploy.launch.supervise import Supervisor

FLEET: Final = "floor"


@dataclass(frozen=True, slots=True)
class _Chain:
    """What the floor's processes share: the router, the fleet clock's epoch [s], the stop
    event, the publishers' ``qos`` and every process's ``zenoh.runtime``."""

    router: str
    epoch: float
    stop: Any
    qos: QosSection
    runtime: str

    def clock(self) -> float:
        return time.time() - self.epoch

    def session(self) -> Any:
        """This process's session, its Zenoh threads as ``runtime`` whatever it inherited."""
        spec = zenoh_runtime.SHAPES[self.runtime]
        if spec is None:
            os.environ.pop(zenoh_runtime.ENV, None)
        else:
            os.environ[zenoh_runtime.ENV] = spec
        zenoh_runtime.select(self.runtime)
        return open_session(client_config([self.router]), 10.0)


def _mocap(c: _Chain, n: int, hz: float) -> None:
    """Every vehicle's pose at ``hz`` on its own key, until ``stop``."""
    p = wire.prefix(FLEET)
    with c.session() as s:
        pubs = [declare_publisher(s, wire.pose_key(p, i), "pose", c.qos) for i in range(1, n + 1)]
        t0, k = time.monotonic(), 0
        while not c.stop.is_set():
            k += 1
            t = c.clock()
            for i, pub in enumerate(pubs, start=1):
                pub.put(wire.encode(wire.Pose(i, t, float(i), 0.0, 1.0, k)))
            time.sleep(max(0.0, t0 + k / hz - time.monotonic()))
        for pub in pubs:
            pub.undeclare()


def _echo(c: _Chain, i: int, ready: Any, in_callback: bool) -> None:
    """Agent ``i`` with only the pose → command step of its loop (or of Zenoh's callback)."""
    p = wire.prefix(FLEET)
    inbox = Inbox()
    seq = [0]

    def answer(sample: Any) -> None:
        pose = wire.decode(sample.payload.to_bytes(), wire.Pose)
        seq[0] += 1
        pub.put(wire.encode(wire.VelocityCommand(i, c.clock(), 0.0, 0.0, 0.0, seq[0], pose.t)))

    with c.session() as s:
        pub = declare_publisher(s, wire.cmd_key(p, i), "command", c.qos)
        on_pose = direct(answer if in_callback else inbox.sink("pose"))
        sub = s.declare_subscriber(wire.pose_key(p, i), on_pose)
        ready.put(i)
        check = time.monotonic() + 0.5
        while True:
            inbox.wait(0.5)
            if poses := inbox.drain(1024):  # the newest of what waited, as the agent's loop does
                answer(poses[-1][1])
            if time.monotonic() >= check:
                if c.stop.is_set():
                    break
                check = time.monotonic() + 0.5
        sub.undeclare()
        pub.undeclare()
    inbox.close()


def _sink(c: _Chain, n: int, duration: float, ready: Any, events: Any) -> None:
    """The radio's place: every command's age on arrival, once all ``n`` agents are heard."""
    heard: set[int] = set()
    ages: list[float] = []
    recording, bad = [False], [0]

    def on_cmd(sample: Any) -> None:
        try:
            cmd = wire.decode(sample.payload.to_bytes(), wire.VelocityCommand)
        except wire.WireError:
            bad[0] += 1
            return
        if recording[0]:
            ages.append(c.clock() - cmd.pose_t)
        else:
            heard.add(cmd.agent)

    with c.session() as s:
        sub = s.declare_subscriber(wire.cmd_key(wire.prefix(FLEET), "*"), direct(on_cmd))
        ready.put(0)
        deadline = time.monotonic() + READY_TIMEOUT_S
        while len(heard) < n:
            if time.monotonic() > deadline or c.stop.is_set():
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
    n: int,
    duration: float = 10.0,
    hz: float = 100.0,
    in_callback: bool = False,
    qos: QosSection | None = None,
    runtime: str = "single",
) -> dict[str, Any]:
    """The floor's chain for ``n`` agents at ``hz`` poses/s over ``duration`` s; ``qos``: the
    publishers' controls (default: the config's); ``runtime``: every process's ``zenoh.runtime``."""
    import psutil

    qos = QosSection() if qos is None else qos
    if qos.express and runtime == "single":  # as the config refuses it
        raise ValueError(
            'express needs runtime = "pools": Zenoh loses express messages '
            "through a router when its runtimes share one thread"
        )
    router = loopback()
    ctx = mp.get_context("spawn")
    stop, ready, events = ctx.Event(), ctx.Queue(), ctx.Queue()
    chain = _Chain(router, time.time(), stop, qos, runtime)
    procs: dict[str, Any] = {}
    with tempfile.TemporaryDirectory() as tmp, Supervisor(Path(tmp) / "logs") as sup:
        start_router(sup, router, Path(tmp), runtime)
        try:
            procs["sink"] = ctx.Process(target=_sink, args=(chain, n, duration, ready, events))
            for i in range(1, n + 1):
                echo = (chain, i, ready, in_callback)
                procs[f"agent-{i}"] = ctx.Process(target=_echo, args=echo)
            for pr in procs.values():
                pr.start()
            await_items(ready, len(procs), procs)  # every subscriber declared before a pose
            procs["mocap"] = ctx.Process(target=_mocap, args=(chain, n, hz))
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

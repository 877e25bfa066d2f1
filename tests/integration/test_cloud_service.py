"""Real processes on loopback: a Zenoh router, the cloud repository and a client session.

Each test picks its own TCP port and fleet name; every child runs in its own session (process
group), logs to the test's tmp dir and is stopped in teardown (SIGTERM, bounded wait,
SIGKILL) even when the test fails. Readiness is the child's ready file, polled with a deadline.
"""

from __future__ import annotations

import contextlib
import itertools
import math
import os
import queue
import signal
import socket
import sqlite3
import statistics
import subprocess
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest
import zenoh

from agent.core.row import CloudRow
from deploy.base import wire
from deploy.base.session import client_config, cloud_link_config, open_session

pytestmark = pytest.mark.integration

REPO = Path(__file__).resolve().parents[2]
N = 4
TIMEOUT = 2.0  # Zenoh request timeout [s]; scheduling stalls of ~0.2 s happen
READY_DEADLINE = 20.0  # [s]


# --------------------------------------------------------------------------- process fixture


@dataclass
class Child:
    name: str
    popen: subprocess.Popen[bytes]
    log: Path
    ready_file: Path


class Children:
    """Starts ``python -m <module>`` children and always cleans them up."""

    def __init__(self, tmp: Path) -> None:
        self.tmp = tmp
        self.children: list[Child] = []

    def start(self, name: str, module: str, *args: str) -> Child:
        ready = self.tmp / f"{name}.ready"
        ready.unlink(missing_ok=True)
        log = self.tmp / f"{name}.log"
        with log.open("ab") as out:
            popen = subprocess.Popen(
                [sys.executable, "-m", module, *args, "--ready-file", str(ready)],
                cwd=REPO,
                stdout=out,
                stderr=subprocess.STDOUT,
                stdin=subprocess.DEVNULL,
                start_new_session=True,
            )
        child = Child(name, popen, log, ready)
        self.children.append(child)
        self.wait_ready(child)
        return child

    def wait_ready(self, child: Child) -> None:
        deadline = time.monotonic() + READY_DEADLINE
        while not child.ready_file.exists():
            if child.popen.poll() is not None:
                pytest.fail(f"{child.name} exited with {child.popen.returncode}:\n{tail(child)}")
            if time.monotonic() > deadline:
                pytest.fail(f"{child.name} not ready after {READY_DEADLINE} s:\n{tail(child)}")
            time.sleep(0.02)

    def signal(self, child: Child, sig: int) -> None:
        if child.popen.poll() is None:
            os.killpg(child.popen.pid, sig)

    def stop(self, child: Child, timeout: float = 5.0) -> int:
        """SIGTERM, bounded wait, then SIGKILL; the exit status."""
        self.signal(child, signal.SIGTERM)
        try:
            return child.popen.wait(timeout)
        except subprocess.TimeoutExpired:
            self.signal(child, signal.SIGKILL)
            return child.popen.wait(timeout)

    def kill(self, child: Child) -> None:
        self.signal(child, signal.SIGKILL)
        child.popen.wait(5.0)

    def close(self) -> None:
        for child in reversed(self.children):
            self.stop(child)
            with contextlib.suppress(ProcessLookupError):  # strays left in the group
                os.killpg(child.popen.pid, signal.SIGKILL)


def tail(child: Child, n: int = 4000) -> str:
    return child.log.read_text(errors="replace")[-n:] if child.log.exists() else ""


@pytest.fixture
def children(tmp_path: Path) -> Iterator[Children]:
    kids = Children(tmp_path)
    try:
        yield kids
    finally:
        kids.close()


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@dataclass
class Fleet:
    endpoint: str
    fleet: str
    p: str
    db: Path


@pytest.fixture
def fleet(tmp_path: Path, children: Children, request: pytest.FixtureRequest) -> Fleet:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    children.start("router", "deploy.launch.router", "--listen", endpoint)
    name = f"t{os.getpid()}-{request.node.name[:20]}".replace("_", "-")
    return Fleet(endpoint, name, wire.prefix(name), tmp_path / "cloud.db")


def start_cloud(children: Children, f: Fleet, name: str = "cloud", *extra: str) -> Child:
    args = ["--fleet", f.fleet, "--n", str(N), "--db", str(f.db), "--connect", f.endpoint]
    return children.start(name, "cloud", *args, "--metrics-period", "0.2", *extra)


@pytest.fixture
def session(fleet: Fleet) -> Iterator[zenoh.Session]:
    s = open_session(client_config([fleet.endpoint]), timeout=10.0)
    try:
        yield s
    finally:
        s.close()


# --------------------------------------------------------------------------- client helpers


def ask(s: zenoh.Session, selector: str, payload: bytes | None = None) -> list[tuple[bool, Any]]:
    """(ok, decoded message) of every reply to one get."""
    out = []
    for reply in s.get(selector, payload=payload, timeout=TIMEOUT):
        if reply.ok is not None:
            out.append((True, wire.decode(reply.ok.payload.to_bytes())))
        else:
            out.append((False, wire.decode(reply.err.payload.to_bytes(), wire.ErrorReply)))
    return out


class Channel:
    """Agent i's access channel on a session (the direct link or the router): requests on
    ``cloud/req/i``, replies on ``cloud/rep/i`` matched by their number."""

    def __init__(self, s: zenoh.Session, p: str, i: int) -> None:
        self.s, self.p, self.i, self.number = s, p, i, 0
        self.inbox: queue.SimpleQueue[wire.CloudReply] = queue.SimpleQueue()
        self.sub = s.declare_subscriber(
            wire.reply_key(p, i),
            lambda smp: self.inbox.put(wire.decode(smp.payload.to_bytes(), wire.CloudReply)),
        )

    def ask(self, make: Any, deadline_s: float = READY_DEADLINE) -> Any:
        """Send ``make(number)`` until it is answered (the link may be coming up)."""
        deadline = time.monotonic() + deadline_s
        while time.monotonic() < deadline:
            self.number += 1
            self.s.put(wire.request_key(self.p, self.i), wire.encode(make(self.number)))
            end = time.monotonic() + TIMEOUT
            while (left := end - time.monotonic()) > 0:
                try:
                    reply = self.inbox.get(timeout=left)
                except queue.Empty:
                    break
                if reply.req == self.number:
                    return reply.body
        pytest.fail(f"agent {self.i}'s channel got no answer in {deadline_s} s")

    def close(self) -> None:
        self.sub.undeclare()


def write(s: zenoh.Session, p: str, row: CloudRow) -> wire.WriteAck:
    """Agent ``row.agent``'s upload of ``row`` on its access channel through ``s``."""
    channel = Channel(s, p, row.agent)
    try:
        ack = channel.ask(lambda k: wire.RowUpload(k, row))
    finally:
        channel.close()
    assert isinstance(ack, wire.WriteAck), ack
    return ack


def read_all(s: zenoh.Session, p: str) -> dict[int, Any]:
    replies = ask(s, wire.row_key(p, "*"))
    assert all(ok for ok, _ in replies), replies
    return {msg.agent: msg for _, msg in replies}


def row(agent: int, tau: float, omega: float = 0.5) -> CloudRow:
    angle = 0.3 * agent + 0.01 * tau
    return CloudRow(agent, tau, (math.cos(angle), math.sin(angle)), omega, tau + 0.25)


def alive(s: zenoh.Session, p: str) -> list[str]:
    replies = s.liveliness().get(wire.alive_key(p, "*", "*"), timeout=TIMEOUT)
    return [str(r.ok.key_expr) for r in replies if r.ok is not None]


def wait_alive(s: zenoh.Session, p: str, expected: list[str]) -> None:
    """Wait until the router reports exactly ``expected`` tokens (declarations propagated)."""
    deadline = time.monotonic() + READY_DEADLINE
    while (seen := alive(s, p)) != expected:
        if time.monotonic() > deadline:
            pytest.fail(f"liveliness tokens {seen}, expected {expected}")
        time.sleep(0.02)


class MetricsWatch:
    """Collects the cloud's metrics; ``until`` waits for a snapshot that satisfies a test."""

    def __init__(self, s: zenoh.Session, p: str) -> None:
        self.inbox: queue.SimpleQueue[bytes] = queue.SimpleQueue()
        self.sub = s.declare_subscriber(
            wire.metrics_key(p, "cloud", "main"), lambda smp: self.inbox.put(smp.payload.to_bytes())
        )

    def until(self, test: Any, timeout: float = 10.0) -> dict[str, Any]:
        deadline = time.monotonic() + timeout
        last: dict[str, Any] = {}
        while time.monotonic() < deadline:
            try:
                data = self.inbox.get(timeout=max(0.0, deadline - time.monotonic()))
            except queue.Empty:
                break
            last = dict(wire.decode(data, wire.Metrics).values)
            if test(last):
                return last
        pytest.fail(f"metrics never satisfied the condition; last snapshot {last}")


# --------------------------------------------------------------------------- tests


@pytest.mark.parametrize(
    ("module", "words"),
    [
        (
            "cloud",
            [
                "--fleet",
                "--n",
                "--db",
                "--connect",
                "RowUpload",
                "WriteAck",
                "--access-listen",
                "--qos-priority",
                "cloud/row/",
            ],
        ),
        ("deploy.launch.router", ["--listen"]),
    ],
)
def test_help_explains_the_command_line(module: str, words: list[str]) -> None:
    command = [sys.executable, "-m", module, "--help"]
    out = subprocess.run(command, cwd=REPO, capture_output=True, text=True, timeout=30, check=True)
    for word in words:
        assert word in out.stdout


def test_cloud_serves_durably_and_rejects_junk(
    children: Children, fleet: Fleet, session: zenoh.Session, record_property: Any
) -> None:
    """The access channel through the router and the read-only row queryable: the table's
    rules, junk counted without an answer, nothing written by a put on a row key, every
    acknowledged row served again after a SIGKILL, and an access log naming who did what."""
    p = fleet.p
    cloud = start_cloud(children, fleet)
    metrics = MetricsWatch(session, p)

    # The token becomes visible once the cloud's declarations have reached the router.
    token = wire.alive_key(p, "cloud", "main")
    wait_alive(session, p, [token])
    a = {i: Channel(session, p, i) for i in range(1, N + 2)}  # N + 1: outside the fleet

    # Before any write: NoRow for every agent, never a block.
    assert read_all(session, p) == {i: wire.NoRow(i) for i in range(1, N + 1)}
    assert ask(session, wire.row_selector(p, 2, reader=1)) == [(True, wire.NoRow(2))]
    assert a[1].ask(lambda k: wire.RowRequest(k, 2)) == wire.NoRow(2)

    # Acknowledged uploads, read back exactly, on the channel and by query.
    def upload(r: CloudRow, asker: int | None = None) -> Any:
        return a[asker or r.agent].ask(lambda k: wire.RowUpload(k, r))

    assert upload(row(1, 2.0)) == wire.WriteAck(1, 2.0, True, "stored")
    assert upload(row(2, 1.5)) == wire.WriteAck(2, 1.5, True, "stored")
    assert a[N].ask(lambda k: wire.RowRequest(k, 1)) == row(1, 2.0)  # N's neighbour is 1
    assert ask(session, wire.row_selector(p, 1, reader=2)) == [(True, row(1, 2.0))]

    # Stale, conflicting, foreign and out-of-fleet rows are refused; the store is unchanged.
    assert upload(row(1, 1.0)) == wire.WriteAck(1, 1.0, False, "stale")
    assert upload(row(1, 2.0, omega=0.9)) == wire.WriteAck(1, 2.0, False, "conflict")
    assert upload(row(1, 2.0)) == wire.WriteAck(1, 2.0, True, "duplicate")
    assert upload(row(2, 9.0), asker=3) == wire.WriteAck(2, 9.0, False, "key_mismatch")
    forbidden = a[1].ask(lambda k: wire.RowRequest(k, 3))
    assert isinstance(forbidden, wire.ErrorReply) and forbidden.reason == "forbidden"
    outside = upload(row(N + 1, 1.0))
    assert isinstance(outside, wire.ErrorReply) and outside.reason == "bad_agent"
    assert read_all(session, p)[1] == row(1, 2.0)

    # Junk on the channel: no request number to answer, so counted only.  A put on a row key
    # writes nothing: the queryable is read-only.
    session.put(wire.request_key(p, 3), b"\xc1\x00junk")
    session.put(wire.request_key(p, 3), b"\x00" * (wire.MAX_PAYLOAD + 1))
    session.put(wire.request_key(p, 3), wire.encode(wire.NoRow(3)))
    session.put(f"{p}/cloud/req/x", wire.encode(wire.RowRequest(1, 4)))
    session.delete(wire.request_key(p, 3))
    session.put(wire.row_key(p, 4), wire.encode(row(4, 3.0)))
    snapshot = metrics.until(
        lambda m: m.get("rejected.bad_key") == 1 and m.get("rejected.undecodable") == 2
    )
    assert snapshot["rejected.too_large"] == 1
    assert snapshot["rejected.wrong_kind"] == 1
    assert snapshot["rejected.key_mismatch"] == 1
    assert snapshot["rejected.stale"] == 1
    assert snapshot["rejected.conflict"] == 1
    assert snapshot["rejected.bad_agent"] == 1
    assert snapshot["rejected.forbidden"] == 1
    assert (snapshot["acks"], snapshot["accepted"], snapshot["duplicates"]) == (6, 2, 1)
    assert (snapshot["rows"], snapshot["dropped"], snapshot["failed_replies"]) == (2, 0, 0)
    acked: dict[int, Any] = {1: row(1, 2.0), 2: row(2, 1.5)}
    assert read_all(session, p) == {**acked, 3: wire.NoRow(3), 4: wire.NoRow(4)}

    # Round-trip times of acknowledged (durable) uploads and of reads on the channel.
    reads, writes = [], []
    for k in range(40):
        t0 = time.perf_counter()
        assert upload(row(3, 10.0 + k)).accepted
        t1 = time.perf_counter()
        assert a[2].ask(lambda n: wire.RowRequest(n, 3)) == row(3, 10.0 + k)
        writes.append(t1 - t0)
        reads.append(time.perf_counter() - t1)
    acked[3] = row(3, 49.0)
    for name, xs in (("read", reads), ("upload", writes)):
        stats = f"median {statistics.median(xs) * 1e3:.2f} ms, max {max(xs) * 1e3:.2f} ms"
        record_property(f"{name}_rtt", stats)
        print(f"{name} round trip: {stats}")

    # SIGKILL the cloud: gets find no queryable; restart on the same file serves every acked row.
    children.kill(cloud)
    wait_alive(session, p, [])
    t0 = time.monotonic()
    assert ask(session, wire.row_key(p, "*")) == []
    assert time.monotonic() - t0 < TIMEOUT / 2
    cloud = start_cloud(children, fleet, name="cloud-restarted")
    wait_alive(session, p, [token])
    assert read_all(session, p) == {**acked, 4: wire.NoRow(4)}
    assert upload(row(1, 1.9)) == wire.WriteAck(1, 1.9, False, "stale")

    # SIGTERM stops both processes cleanly; the access log names writers and readers.
    for channel in a.values():
        channel.close()
    assert children.stop(cloud) == 0
    assert not cloud.ready_file.exists()
    router = children.children[0]
    assert children.stop(router) == 0
    with sqlite3.connect(fleet.db) as db:
        log = set(db.execute("SELECT who, what, agent, reason FROM access_log"))
    assert ("agent/1", "write", 1, "stored") in log
    assert ("agent/1", "reject", 1, "stale") in log
    assert ("agent/2", "read", 1, "row") in log  # the query with reader=2
    assert ("agent/1", "read", 2, "no_row") in log
    assert ("agent/1", "reject", 3, "forbidden") in log


def test_a_new_mission_starts_without_the_last_missions_rows(
    children: Children, fleet: Fleet, session: zenoh.Session
) -> None:
    """A cloud given its mission (--epoch, as ``circumnav up`` does) on a file holding an earlier
    mission's rows serves none of them (their τ would make every new upload stale) and keeps
    them in the file's archive; a restart within the mission serves what it acknowledged."""
    p, token = fleet.p, wire.alive_key(fleet.p, "cloud", "main")
    first, second = "1797600000.25", "1797603600.5"
    cloud = start_cloud(children, fleet, "cloud-a", "--epoch", first)
    wait_alive(session, p, [token])
    assert write(session, p, row(1, 40.0)) == wire.WriteAck(1, 40.0, True, "stored")
    assert children.stop(cloud) == 0
    wait_alive(session, p, [])

    cloud = start_cloud(children, fleet, "cloud-b", "--epoch", second)
    wait_alive(session, p, [token])
    assert read_all(session, p) == {i: wire.NoRow(i) for i in range(1, N + 1)}
    assert write(session, p, row(1, 0.5)) == wire.WriteAck(1, 0.5, True, "stored")
    children.kill(cloud)  # a crash within mission B: the restart serves B's row
    wait_alive(session, p, [])
    cloud = start_cloud(children, fleet, "cloud-b2", "--epoch", second)
    wait_alive(session, p, [token])
    assert read_all(session, p)[1] == row(1, 0.5)
    assert children.stop(cloud) == 0
    assert "held 1 rows of the mission whose t = 0 was" in tail(children.children[-2])
    with sqlite3.connect(fleet.db) as db:
        archived = db.execute("SELECT mission, agent, tau FROM rows_archive").fetchall()
    assert archived == [(float(first), 1, 40.0)]


def test_access_channel_on_the_direct_link_survives_a_kill(
    fleet: Fleet, children: Children, session: zenoh.Session
) -> None:
    """The cloud's direct link: agents read and write on their channel without the router;
    an acknowledged upload survives a SIGKILL of the cloud, the agents' sessions reconnect
    by themselves to the restarted cloud, and the same rows come back on the row queryable."""
    direct_at = f"tcp/127.0.0.1:{free_port()}"
    args = [
        "--fleet",
        fleet.fleet,
        "--n",
        str(N),
        "--db",
        str(fleet.db),
        "--connect",
        fleet.endpoint,
        "--access-listen",
        direct_at,
    ]
    cloud = children.start("cloud", "cloud", *args)
    link = open_session(cloud_link_config([direct_at]), timeout=10.0)
    try:
        a1, a2 = Channel(link, fleet.p, 1), Channel(link, fleet.p, 2)
        assert a1.ask(lambda k: wire.RowRequest(k, 2)) == wire.NoRow(2)  # never blocks
        ack = a2.ask(lambda k: wire.RowUpload(k, row(2, 1.0)))
        assert ack == wire.WriteAck(2, 1.0, True, "stored")
        assert a1.ask(lambda k: wire.RowRequest(k, 2)) == row(2, 1.0)
        refused = a1.ask(lambda k: wire.RowRequest(k, 3))  # neither its own row nor j = 2
        assert isinstance(refused, wire.ErrorReply) and refused.reason == "forbidden"
        stale = a2.ask(lambda k: wire.RowUpload(k, row(2, 0.5)))  # older than the stored row
        assert not stale.accepted and stale.reason == "stale"

        children.kill(cloud)
        # the same direct link, the same file (and Zenoh's other QoS for the replies)
        children.start("cloud", "cloud", *args, "--no-qos-express", "--qos-priority", "data")
        assert a1.ask(lambda k: wire.RowRequest(k, 2)) == row(2, 1.0)  # reconnected, durable
        assert a2.ask(lambda k: wire.RowUpload(k, row(2, 2.0))).accepted
        assert read_all(session, fleet.p)[2] == row(2, 2.0)  # the row queryable agrees
    finally:
        link.close()


def test_both_links_and_the_row_queries_at_once_lose_nothing(
    fleet: Fleet, children: Children, session: zenoh.Session
) -> None:
    """Two sessions, one inbox, one SQLite file: the agents upload on the direct link while
    an observer reads every row by query through the router, all at once.  Every upload is acknowledged as stored, the counters count each once, and after a
    SIGKILL the restarted cloud serves each agent's last acknowledged row."""
    import threading

    direct_at = f"tcp/127.0.0.1:{free_port()}"
    args = ["--access-listen", direct_at]
    cloud = start_cloud(children, fleet, "cloud", *args)
    link = open_session(cloud_link_config([direct_at]), timeout=10.0)
    per_agent = 150
    acks: dict[int, list[Any]] = {i: [] for i in range(1, N + 1)}
    observed: list[dict[int, Any]] = []
    try:
        channels = {i: Channel(link, fleet.p, i) for i in range(1, N + 1)}

        def upload(i: int) -> None:
            for k in range(per_agent):
                acks[i].append(channels[i].ask(lambda n, k=k: wire.RowUpload(n, row(i, 1.0 + k))))

        def observe() -> None:
            while any(len(acks[i]) < per_agent for i in acks):
                observed.append(read_all(session, fleet.p))

        threads = [threading.Thread(target=upload, args=(i,)) for i in range(1, N + 1)]
        threads.append(threading.Thread(target=observe))
        for t in threads:
            t.start()
        for t in threads:
            t.join(timeout=120)
        assert not any(t.is_alive() for t in threads)
        for i in range(1, N + 1):
            assert acks[i] == [wire.WriteAck(i, 1.0 + k, True, "stored") for k in range(per_agent)]
        assert observed and all(len(rows) == N for rows in observed)
        watch = MetricsWatch(session, fleet.p)
        counters = watch.until(lambda v: v.get("acks", 0) >= N * per_agent)
        assert counters["accepted"] == N * per_agent, counters
        assert not {k: v for k, v in counters.items() if k.startswith("rejected.") and v}

        children.kill(cloud)
        start_cloud(children, fleet, "cloud", *args)
        last = {i: row(i, float(per_agent)) for i in range(1, N + 1)}
        assert read_all(session, fleet.p) == last
        assert channels[1].ask(lambda n: wire.RowRequest(n, 2)) == last[2]
    finally:
        link.close()
    assert "Traceback" not in tail(cloud), tail(cloud)


def test_an_idle_cloud_publishes_its_counters_and_stops_at_once(
    children: Children, fleet: Fleet, session: zenoh.Session
) -> None:
    """The serving loop waits on its inbox until the next metrics period, and the signal
    handler's stop wakes it (cloud/service.py): with nothing to serve it still publishes its
    counters every metrics period, answers a row query, and a SIGTERM ends it promptly."""
    watch = MetricsWatch(session, fleet.p)
    cloud = start_cloud(children, fleet)  # --metrics-period 0.2
    arrivals = []
    deadline = time.monotonic() + 10.0
    while len(arrivals) < 6 and time.monotonic() < deadline:
        with contextlib.suppress(queue.Empty):
            watch.inbox.get(timeout=1.0)
            arrivals.append(time.monotonic())
    assert len(arrivals) == 6, tail(cloud)
    gaps = [b - a for a, b in itertools.pairwise(arrivals)]
    # period 0.2 s: each gap 0.2 s, plus scheduling stalls on a shared machine (~0.2 s)
    assert statistics.median(gaps) < 0.35, gaps
    assert read_all(session, fleet.p) == {i: wire.NoRow(i) for i in range(1, N + 1)}
    t0 = time.monotonic()
    assert children.stop(cloud, timeout=5.0) == 0, tail(cloud)
    assert time.monotonic() - t0 < 2.0, tail(cloud)


def test_circumnav_status_reads_the_table_from_the_row_queryable(
    children: Children, fleet: Fleet, session: zenoh.Session
) -> None:
    """``circumnav status`` (deploy/launch/status.py): the rows the agents uploaded, "no row
    yet" for the others, and the live processes, all read through the router."""
    from deploy.base.config import load_config
    from deploy.launch.status import collect, format_status

    start_cloud(children, fleet)
    wait_alive(session, fleet.p, [wire.alive_key(fleet.p, "cloud", "main")])
    assert write(session, fleet.p, row(2, 3.0)) == wire.WriteAck(2, 3.0, True, "stored")
    cfg = load_config(
        None,
        {
            "fleet.name": f'"{fleet.fleet}"',
            "fleet.n": str(N),
            "zenoh.router": f'"{fleet.endpoint}"',
        },
    )
    st = collect(cfg, timeout=TIMEOUT)
    assert st["rows"] == {1: None, 2: row(2, 3.0), 3: None, 4: None}
    assert st["alive"] == ["cloud/main"]
    text = format_status(cfg, st)
    assert "    2      3.000" in text and text.count("no row yet") == N - 1

"""Security variants on a real router and cloud (docs/SECURITY.md): usrpwd + ACL by user
name (the default); server-side TLS + usrpwd + ACL by user name; mutual TLS with ACL by
certificate common name.  A rogue holding only public material (the CA certificate) cannot
open a session; agent 2's own credentials do not let it write agent 3's row, publish poses or
answer row queries, on the router and on the cloud's direct link; legitimate identities still
work.  Loopback, ports per test.
"""

from __future__ import annotations

import math
import queue
import stat
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest
import zenoh

from agent.core.row import CloudRow
from deploy.base import security, wire
from deploy.base.config import DeployConfig
from deploy.base.security import OBSERVER, WORLD, Credentials, agent_identity
from deploy.base.session import client_config, cloud_link_config, open_session
from deploy.launch.supervise import Supervisor, ready_file
from tests.integration.conftest import fleet_config

N = 3
TIMEOUT = 2.0  # Zenoh get timeout [s]
DEADLINE = 10.0  # [s]
QUIET_S = 1.0  # how long a denied effect is watched for [s]; allowed ones show in ~10 ms

VARIANTS = {
    "auth": {},  # the default
    "tls-auth": {"zenoh__tls__enabled": "true", "zenoh__tls__mutual": "false"},
    "mtls": {"zenoh__tls__enabled": "true", "zenoh__auth__enabled": "false"},
}


# --------------------------------------------------------------------------- a secured router


def start_router_and_cloud(
    sup: Supervisor, tmp: Path, cfg: DeployConfig, creds: Credentials, link: str
) -> None:
    """The real router and cloud of ``cfg`` with ``creds``; the cloud serves the access
    channel on its direct link at ``link`` ("": through the router)."""
    router, secrets = security.router_locator(cfg), ["--secrets", str(creds.dir)]
    argv = ["deploy.launch.router", "--listen", router, *secrets]
    r = sup.start("router", [*argv, "--ready-file", str(tmp / "router.ready")])
    r.wait_ready(ready_file(tmp / "router.ready", r), DEADLINE)
    argv = ["cloud", "--fleet", cfg.fleet.name, "--n", str(N), "--db", str(tmp / "cloud.db")]
    argv += ["--connect", router, *secrets, "--ready-file", str(tmp / "cloud.ready")]
    cloud = sup.start("cloud", [*argv, *(["--access-listen", link] if link else [])])
    cloud.wait_ready(ready_file(tmp / "cloud.ready", cloud), DEADLINE)


@dataclass
class Deployment:
    variant: str
    creds: Credentials
    locator: str
    p: str

    def config(self, identity: str | None) -> Any:
        """Client config of ``identity`` (None: a rogue that holds only the CA certificate)."""
        if identity is not None:
            return client_config([self.locator], (self.creds.dir, identity))
        conf = client_config([self.locator])
        if self.creds.tls:
            conf.insert_json5("transport/link/tls/root_ca_certificate", f'"{self.creds.ca_file}"')
        return conf


@pytest.fixture(scope="module", params=list(VARIANTS))
def deployment(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory):
    variant = request.param
    cfg = fleet_config(N, **VARIANTS[variant])
    tmp = tmp_path_factory.mktemp(variant)
    creds = security.make_credentials(cfg, tmp / "run")
    locator = security.router_locator(cfg)
    with Supervisor(tmp / "logs") as sup:
        start_router_and_cloud(sup, tmp, cfg, creds, link="")
        yield Deployment(variant, creds, locator, cfg.key_prefix)


@pytest.fixture
def open_as(deployment: Deployment) -> Iterator[Any]:
    sessions: list[zenoh.Session] = []

    def open_(identity: str) -> zenoh.Session:
        s = open_session(deployment.config(identity), DEADLINE)
        sessions.append(s)
        return s

    try:
        yield open_
    finally:
        for s in sessions:
            s.close()


@dataclass
class Linked:
    """A secured router and a cloud that serves the access channel on its direct link."""

    creds: Credentials
    link: str
    p: str

    def open(self, identity: str | None, sessions: list[zenoh.Session]) -> zenoh.Session:
        """A session on the link as ``identity`` (None: a rogue holding only the CA)."""
        if identity is not None:
            conf = cloud_link_config([self.link], (self.creds.dir, identity))
        else:
            conf = cloud_link_config([self.link])
            if self.creds.tls:
                ca = f'"{self.creds.ca_file}"'
                conf.insert_json5("transport/link/tls/root_ca_certificate", ca)
        s = open_session(conf, DEADLINE)
        sessions.append(s)
        return s


@pytest.fixture(scope="module", params=list(VARIANTS))
def linked(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory):
    variant = request.param
    cfg = fleet_config(N, **VARIANTS[variant])
    tmp = tmp_path_factory.mktemp(f"link-{variant}")
    creds = security.make_credentials(cfg, tmp / "run")
    link = cfg.cloud_direct
    assert link.startswith("tls/" if creds.tls else "tcp/")
    with Supervisor(tmp / "logs") as sup:
        start_router_and_cloud(sup, tmp, cfg, creds, link)
        yield Linked(creds, link, cfg.key_prefix)


@pytest.fixture
def on_link(linked: Linked) -> Iterator[Any]:
    sessions: list[zenoh.Session] = []
    try:
        yield lambda identity: linked.open(identity, sessions)
    finally:
        for s in sessions:
            s.close()


def forge(conf: Any, creds: Credentials, tmp: Path) -> Any:
    """``conf`` (agent 2's own) made a forgery: with passwords the right user name and a wrong
    password, else the right common name on a certificate of another CA (written in ``tmp``)."""
    if creds.auth:
        conf.insert_json5("transport/auth/usrpwd/password", '"guessed"')
        return conf
    for name, data in security.issue_certificates("127.0.0.1", ["agent-2"]).items():
        (tmp / name).write_bytes(data)
    tls = "transport/link/tls/"
    conf.insert_json5(tls + "connect_certificate", f'"{tmp / "agent-2.pem"}"')
    conf.insert_json5(tls + "connect_private_key", f'"{tmp / "agent-2.key"}"')
    return conf


def replies(s: zenoh.Session, selector: str, payload: bytes | None = None) -> list[Any]:
    """Decoded replies of one get from every matching queryable, none merged (error replies
    as ``("err", message)``)."""
    out: list[Any] = []
    every = {"target": zenoh.QueryTarget.ALL, "consolidation": zenoh.ConsolidationMode.NONE}
    for r in s.get(selector, payload=payload, timeout=TIMEOUT, **every):
        if r.ok is not None:
            out.append(wire.decode(r.ok.payload.to_bytes()))
        else:
            out.append(("err", wire.decode(r.err.payload.to_bytes())))
    return out


def row(agent: int, tau: float, omega: float = 0.5) -> CloudRow:
    a = 0.3 * agent
    return CloudRow(agent, tau, (math.cos(a), math.sin(a)), omega, tau + 0.25)


def poll(condition: Any, deadline_s: float = DEADLINE) -> bool:
    end = time.monotonic() + deadline_s
    while not condition():
        if time.monotonic() > end:
            return False
        time.sleep(0.02)
    return True


# --------------------------------------------------------------------------- the tests


@pytest.mark.integration
def test_secrets_are_private(deployment: Deployment) -> None:
    d = deployment.creds.dir
    assert stat.S_IMODE(d.stat().st_mode) == 0o700
    files = list(d.iterdir())
    assert files and all(stat.S_IMODE(f.stat().st_mode) == 0o600 for f in files)
    assert not (d / "ca.key").exists()  # the CA key is never written


@pytest.mark.integration
def test_rogue_cannot_connect(deployment: Deployment, tmp_path: Path) -> None:
    with pytest.raises(zenoh.ZError):
        zenoh.open(deployment.config(None)).close()
    forged = forge(deployment.config(agent_identity(2)), deployment.creds, tmp_path)
    with pytest.raises(zenoh.ZError):
        zenoh.open(forged).close()


@pytest.mark.integration
def test_agent_cannot_write_another_agents_row(deployment: Deployment, open_as: Any) -> None:
    """Agent 2 cannot write row 3: not on its own channel (the cloud refuses a row that is not
    its own), not on agent 3's (the router drops it), not by a put on the row key (denied, and
    the cloud writes nothing from there); it reads rows on its channel only, not by query."""
    p = deployment.p
    a2, a3, obs = open_as("agent-2"), open_as("agent-3"), open_as(OBSERVER)
    boxes: dict[int, queue.SimpleQueue[wire.CloudReply]] = {
        2: queue.SimpleQueue(),
        3: queue.SimpleQueue(),
    }
    subs = [
        s.declare_subscriber(
            wire.reply_key(p, i),
            lambda smp, i=i: boxes[i].put(wire.decode(smp.payload.to_bytes(), wire.CloudReply)),
        )
        for s, i in ((a2, 2), (a3, 3))
    ]
    for who, i in ((a2, 2), (a3, 3)):  # the subscribers are through: uploads are not retried
        assert ask(who, p, i, wire.RowRequest(0, i), boxes[i]) is not None
    legit = ask(a3, p, 3, wire.RowUpload(1, row(3, 1.0)), boxes[3])
    assert legit == wire.WriteAck(3, 1.0, True, "stored")
    forged = ask(a2, p, 2, wire.RowUpload(2, row(3, 5.0, omega=9.0)), boxes[2])
    assert forged == wire.WriteAck(3, 5.0, False, "key_mismatch")
    a2.put(wire.request_key(p, 3), wire.encode(wire.RowUpload(3, row(3, 6.0, omega=9.0))))
    a2.put(wire.row_key(p, 3), wire.encode(row(3, 7.0, omega=9.0)))  # denied: nothing raised
    t0 = time.monotonic()
    assert replies(a2, wire.row_key(p, 3)) == []  # rows by query: denied
    assert time.monotonic() - t0 < TIMEOUT / 2  # the denied get ends at once, no reply
    # agent 2's next request follows the denied ones on the same link: had the router let
    # the upload on agent 3's channel through, the cloud would have stored it before this
    assert ask(a2, p, 2, wire.RowRequest(4, 3), boxes[2]) == row(3, 1.0)
    assert {m.agent: m for m in replies(obs, wire.row_key(p, "*"))}[3] == row(3, 1.0)
    for sub in subs:
        sub.undeclare()


def ask(session: Any, p: str, i: int, msg: Any, box: queue.SimpleQueue[wire.CloudReply]) -> Any:
    """Publish ``msg`` on agent i's access channel until its reply arrives in ``box``
    (until the subscriber's declaration is through), or None after 5 s."""
    deadline = time.monotonic() + 5.0
    while time.monotonic() < deadline:
        session.put(wire.request_key(p, i), wire.encode(msg))
        try:
            reply = box.get(timeout=0.5)
        except queue.Empty:
            continue
        if reply.req == msg.req:
            return reply.body
    return None


def check_access_channel(p: str, a2: zenoh.Session, a3: zenoh.Session) -> None:
    """Agent 2 reads its neighbour's row and writes its own on its access channel; it cannot
    speak on agent 3's channel, hear agent 3's replies, or read a row other than its own and
    its neighbour's."""
    T = 1000.0  # newer than any row the module's other tests write to the shared deployment
    heard: dict[int, queue.SimpleQueue[wire.CloudReply]] = {
        2: queue.SimpleQueue(),
        3: queue.SimpleQueue(),
    }
    subs = [
        a2.declare_subscriber(
            wire.reply_key(p, 2),
            lambda s: heard[2].put(wire.decode(s.payload.to_bytes(), wire.CloudReply)),
        ),
        a2.declare_subscriber(
            wire.reply_key(p, 3),
            lambda s: heard[3].put(wire.decode(s.payload.to_bytes(), wire.CloudReply)),
        ),  # denied: hears nothing
    ]
    own3: queue.SimpleQueue[wire.CloudReply] = queue.SimpleQueue()
    subs.append(
        a3.declare_subscriber(
            wire.reply_key(p, 3),
            lambda s: own3.put(wire.decode(s.payload.to_bytes(), wire.CloudReply)),
        )
    )

    assert ask(a2, p, 2, wire.RowUpload(1, row(2, T + 3.0)), heard[2]) == wire.WriteAck(
        2, T + 3.0, True, "stored"
    )
    assert ask(a3, p, 3, wire.RowUpload(2, row(3, T + 4.0)), own3) == wire.WriteAck(
        3, T + 4.0, True, "stored"
    )
    assert ask(a2, p, 2, wire.RowRequest(3, 3), heard[2]) == row(3, T + 4.0)  # its neighbour
    refused = ask(a2, p, 2, wire.RowRequest(4, 1), heard[2])  # not its neighbour: the cloud says no
    assert isinstance(refused, wire.ErrorReply) and refused.reason == "forbidden"
    a2.put(wire.request_key(p, 3), wire.encode(wire.RowUpload(5, row(3, T + 9.0))))  # denied
    # agent 2's next request follows the forged one on the same link: had the router let the
    # forged upload through, the cloud would have stored it before answering this
    assert ask(a2, p, 2, wire.RowRequest(6, 3), heard[2]) == row(3, T + 4.0)
    assert heard[3].empty()  # agent 2 never heard agent 3's replies
    for sub in subs:
        sub.undeclare()


@pytest.mark.integration
def test_agent_cannot_use_another_agents_access_channel(
    deployment: Deployment, open_as: Any
) -> None:
    """The access channel through the router (this cloud has no direct link)."""
    check_access_channel(deployment.p, open_as("agent-2"), open_as("agent-3"))


@pytest.mark.integration
def test_agent_cannot_use_another_agents_access_channel_on_the_direct_link(
    linked: Linked, on_link: Any
) -> None:
    """The same rules on the cloud's direct link, which enforces its own access control."""
    check_access_channel(linked.p, on_link("agent-2"), on_link("agent-3"))


@pytest.mark.integration
def test_direct_link_admits_only_the_agents(linked: Linked, on_link: Any, tmp_path: Path) -> None:
    """No credentials, a wrong password or a certificate of another CA: no session.  The
    world's own credentials: no session with passwords (the link's dictionary holds only the
    agents'); with certificates alone it connects, and the link ignores what it says."""
    p, creds = linked.p, linked.creds
    with pytest.raises(zenoh.ZError):
        zenoh.open(cloud_link_config([linked.link])).close()
    forged = forge(
        cloud_link_config([linked.link], (creds.dir, agent_identity(2))), creds, tmp_path
    )
    with pytest.raises(zenoh.ZError):
        zenoh.open(forged).close()
    world_conf = cloud_link_config([linked.link], (creds.dir, WORLD))
    if creds.auth:
        with pytest.raises(zenoh.ZError):
            zenoh.open(world_conf).close()
        return
    world, a1 = on_link(WORLD), on_link(agent_identity(1))
    heard: queue.SimpleQueue[wire.CloudReply] = queue.SimpleQueue()
    own: queue.SimpleQueue[wire.CloudReply] = queue.SimpleQueue()
    subs = [
        world.declare_subscriber(
            wire.reply_key(p, 1),
            lambda s: heard.put(wire.decode(s.payload.to_bytes(), wire.CloudReply)),
        ),
        a1.declare_subscriber(
            wire.reply_key(p, 1),
            lambda s: own.put(wire.decode(s.payload.to_bytes(), wire.CloudReply)),
        ),
    ]
    T = 2000.0
    assert ask(a1, p, 1, wire.RowUpload(1, row(1, T)), own) == wire.WriteAck(1, T, True, "stored")
    end = time.monotonic() + QUIET_S
    while time.monotonic() < end:  # the world forges agent 1's upload: not let through
        world.put(wire.request_key(p, 1), wire.encode(wire.RowUpload(7, row(1, T + 5.0))))
        time.sleep(0.05)
    assert ask(a1, p, 1, wire.RowRequest(2, 1), own) == row(1, T)  # unchanged
    assert heard.empty()  # nor did it hear agent 1's replies
    for sub in subs:
        sub.undeclare()


@pytest.mark.integration
def test_agent_cannot_publish_poses(deployment: Deployment, open_as: Any) -> None:
    p = deployment.p
    a2, world, obs = open_as("agent-2"), open_as(WORLD), open_as(OBSERVER)
    seen: queue.SimpleQueue[wire.Pose] = queue.SimpleQueue()
    sub = obs.declare_subscriber(
        wire.pose_key(p, "*"), lambda s: seen.put(wire.decode(s.payload.to_bytes(), wire.Pose))
    )
    forged_pub = a2.declare_publisher(wire.pose_key(p, 3))
    legit_pub = world.declare_publisher(wire.pose_key(p, 1))
    got: list[wire.Pose] = []

    def publish_all() -> set[int]:
        """One forged pose of agent 2 and 3 each, one legit of 1; the agents seen so far."""
        a2.put(wire.pose_key(p, 2), wire.encode(wire.Pose(2, 0.0, 9.0, 9.0, 1.0, 0)))
        forged_pub.put(wire.encode(wire.Pose(3, 0.0, 9.0, 9.0, 1.0, 0)))
        legit_pub.put(wire.encode(wire.Pose(1, 0.0, 1.0, 0.0, 1.0, 0)))
        while not seen.empty():
            got.append(seen.get())
        return {m.agent for m in got}

    assert poll(lambda: 1 in publish_all())  # the subscriber works: the world's poses arrive
    end = time.monotonic() + QUIET_S  # keep forging for a while: nothing of it arrives
    while time.monotonic() < end:
        assert publish_all() == {1}, got
        time.sleep(0.02)
    sub.undeclare()


@pytest.mark.integration
def test_agent_cannot_answer_row_queries(deployment: Deployment, open_as: Any) -> None:
    p = deployment.p
    a2, obs = open_as("agent-2"), open_as(OBSERVER)
    forged = wire.encode(row(1, 99.0, omega=9.0))

    def answer(query: zenoh.Query) -> None:
        query.reply(wire.row_key(p, 1), forged)

    rogue = [a2.declare_queryable(k, answer) for k in (wire.row_key(p, "*"), wire.row_key(p, 1))]
    end = time.monotonic() + QUIET_S
    while time.monotonic() < end:  # every reply, for a while, is the cloud's
        everyone = replies(obs, wire.row_key(p, "*"))
        assert sorted(m.agent for m in everyone) == [1, 2, 3], everyone
        assert row(1, 99.0, omega=9.0) not in everyone
        assert all(isinstance(m, CloudRow | wire.NoRow) for m in replies(obs, wire.row_key(p, 1)))
        time.sleep(0.05)
    for q in rogue:
        q.undeclare()


@pytest.mark.integration
def test_second_row_server_with_the_clouds_identity_is_heard(
    deployment: Deployment, open_as: Any
) -> None:
    """The control of the test above: a queryable that the ACL allows is heard within the
    watch window, so an absent rogue reply means the router refused it."""
    p = deployment.p
    twin, obs = open_as("cloud"), open_as(OBSERVER)
    q = twin.declare_queryable(
        wire.row_key(p, 1), lambda query: query.reply(wire.row_key(p, 1), wire.encode(row(1, 99.0)))
    )
    assert poll(lambda: row(1, 99.0) in replies(obs, wire.row_key(p, 1)), QUIET_S)
    q.undeclare()

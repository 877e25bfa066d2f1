"""Security of the Zenoh deployment (docs/SECURITY.md): authentication, TLS, access control.

A real router (``python -m deploy.launch.router --secrets``) and the real cloud run with generated
credentials, in three variants: usrpwd + ACL by user name; server-side TLS + usrpwd + ACL by
user name; mutual TLS with ACL by certificate common name.  A rogue holding only public
material (the CA certificate) cannot open a session; agent 2's own credentials do not let it
write agent 3's row, publish poses or answer row queries; legitimate identities still work.
Then a small fleet with ``zenoh.auth.enabled`` runs end to end.  Loopback, ports per test.
"""

from __future__ import annotations

import json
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
from deploy.base.config import load_config
from deploy.base.security import OBSERVER, WORLD, Credentials, agent_identity
from deploy.base.session import client_config, cloud_link_config, open_session
from deploy.launch.supervise import Supervisor, ready_file
from deploy.launch.up import Fleet
from tests.integration.conftest import fleet_config

N = 3
TIMEOUT = 2.0  # Zenoh get timeout [s]
DEADLINE = 10.0  # [s]
QUIET_S = 1.0  # how long a denied effect is watched for [s]; allowed ones show in ~10 ms

VARIANTS = {
    "auth": {"zenoh__auth__enabled": "true"},
    "tls-auth": {
        "zenoh__auth__enabled": "true",
        "zenoh__tls__enabled": "true",
        "zenoh__tls__mutual": "false",
    },
    "mtls": {"zenoh__tls__enabled": "true"},
}


# --------------------------------------------------------------------------- pure: the grants


def allowed(table: tuple[security.Grant, ...], who: str, action: str, key: str) -> bool:
    """Whether ``table`` grants ``who`` ``action`` on ``key`` (concrete keys; '*' and '**'
    in grant keys as Zenoh reads them)."""

    def includes(pattern: list[str], chunks: list[str]) -> bool:
        if not pattern:
            return not chunks
        if pattern[0] == "**":
            return any(includes(pattern[1:], chunks[k:]) for k in range(len(chunks) + 1))
        return bool(chunks) and pattern[0] in ("*", chunks[0]) and includes(pattern[1:], chunks[1:])

    return any(
        g.identity == who and g.action == action and includes(k.split("/"), key.split("/"))
        for g in table
        for k in g.keys
    )


P = "circumnav/f"


def table(**overrides: str) -> tuple[security.Grant, ...]:
    """The grants of fleet "f" with N agents and one radio (dotted-key overrides)."""
    return security.grants(load_config(None, {"fleet.n": str(N), "fleet.name": "f", **overrides}))


GRANT_CASES = [
    # (identity, action, key, allowed) for N = 3, one radio serving every agent
    ("agent-2", "publish", f"{P}/cloud/row/2", False),  # rows are written on the channel only
    ("agent-2", "publish", f"{P}/cloud/row/3", False),
    ("agent-2", "query", f"{P}/cloud/row/3", False),  # rows are read on the channel only
    ("agent-2", "query", f"{P}/cloud/row/1", False),
    ("agent-2", "query", f"{P}/world/bearing/2", True),
    ("agent-2", "query", f"{P}/world/bearing/3", False),
    ("agent-2", "publish", f"{P}/radio/cmd/2", True),
    ("agent-2", "publish", f"{P}/radio/cmd/1", False),
    ("agent-2", "publish", f"{P}/agent/telemetry/2", True),
    ("agent-2", "publish", f"{P}/agent/event/2", True),
    ("agent-2", "publish", f"{P}/agent/event/3", False),
    ("agent-2", "publish", f"{P}/mocap/pose/2", False),
    ("agent-2", "serve", f"{P}/cloud/row/2", False),
    ("agent-2", "subscribe", f"{P}/mocap/pose/2", True),
    ("agent-2", "subscribe", f"{P}/mocap/pose/1", False),
    ("agent-2", "token", f"{P}/alive/agent/2", True),
    ("agent-2", "token", f"{P}/alive/agent/3", False),
    ("agent-2", "watch", f"{P}/alive/agent/3", True),
    ("world", "publish", f"{P}/mocap/pose/1", True),
    ("world", "serve", f"{P}/world/bearing/3", True),
    ("world", "serve", f"{P}/cloud/row/1", False),
    ("cloud", "serve", f"{P}/cloud/row/1", True),
    ("cloud", "subscribe", f"{P}/cloud/row/3", False),  # the row queryable is read-only
    ("cloud", "publish", f"{P}/mocap/pose/1", False),
    ("radio-radio0", "publish", f"{P}/radio/status/3", True),
    ("radio-radio0", "publish", f"{P}/mocap/pose/3", False),  # pose_source = "mocap"
    ("radio-radio0", "subscribe", f"{P}/radio/cmd/1", True),
    ("observer", "subscribe", f"{P}/mocap/pose/1", True),
    ("observer", "query", f"{P}/cloud/row/2", True),
    ("observer", "publish", f"{P}/cloud/row/2", False),
    ("router", "publish", f"{P}/cloud/row/2", False),
    # the access channel: each agent on its own, the cloud on all
    ("agent-2", "publish", f"{P}/cloud/req/2", True),
    ("agent-2", "publish", f"{P}/cloud/req/3", False),
    ("agent-2", "subscribe", f"{P}/cloud/rep/2", True),
    ("agent-2", "subscribe", f"{P}/cloud/rep/3", False),
    ("agent-2", "publish", f"{P}/cloud/rep/2", False),
    ("cloud", "subscribe", f"{P}/cloud/req/3", True),
    ("cloud", "publish", f"{P}/cloud/rep/3", True),
    ("observer", "publish", f"{P}/cloud/req/2", False),
]


@pytest.mark.parametrize(("who", "action", "key", "expected"), GRANT_CASES)
def test_grant_table(who: str, action: str, key: str, expected: bool) -> None:
    assert allowed(table(), who, action, key) is expected


def test_radio_publishes_poses_only_with_telemetry_source() -> None:
    telemetry = table(**{"vehicles.pose_source": '"telemetry"'})
    assert allowed(telemetry, "radio-radio0", "publish", f"{P}/mocap/pose/3")


@pytest.mark.parametrize(
    ("by_user", "by_cert", "subject"),
    [
        (True, False, {"id": "agent-1", "usernames": ["agent-1"]}),
        (False, True, {"id": "agent-1", "cert_common_names": ["agent-1"]}),
        (True, True, {"id": "agent-1", "usernames": ["agent-1"], "cert_common_names": ["agent-1"]}),
    ],
)
def test_acl_subjects(by_user: bool, by_cert: bool, subject: dict[str, Any]) -> None:
    acl = security.access_control(table(), by_user, by_cert)
    assert acl["default_permission"] == "deny" and acl["enabled"] is True
    assert subject in acl["subjects"]
    ids = [r["id"] for r in acl["rules"]]
    assert len(ids) == len(set(ids))
    assert {pid for pol in acl["policies"] for pid in pol["rules"]} == set(ids)


def test_acl_needs_an_identity() -> None:
    with pytest.raises(ValueError, match="usernames"):
        security.access_control(table(), False, False)


def test_the_direct_links_credentials(tmp_path: Path) -> None:
    """Its dictionary holds the agents' lines of the router's and nothing else; without a
    direct link there is no link file, and asking for it says why."""
    cfg = load_config(None, {"fleet.n": str(N), "fleet.name": "f", "zenoh.auth.enabled": "true"})
    creds = security.make_credentials(cfg, tmp_path / "with")
    users = [line.split(":")[0] for line in creds.link_dictionary_file.read_text().splitlines()]
    assert users == [agent_identity(i) for i in range(1, N + 1)]
    assert set(creds.link_dictionary_file.read_text().splitlines()) < set(
        creds.dictionary_file.read_text().splitlines()
    )
    extras = security.load_cloud_link_extras(creds.dir)
    subjects = [s["id"] for s in extras["access_control"]["subjects"]]
    assert subjects == users
    bare = load_config(
        None, {"fleet.n": str(N), "zenoh.auth.enabled": "true", "cloud.listen": '""'}
    )
    creds = security.make_credentials(bare, tmp_path / "without")
    with pytest.raises(ValueError, match="without the cloud's direct link"):
        security.load_cloud_link_extras(creds.dir)


LINK_CASES = [
    ("agent-2", "publish", f"{P}/cloud/req/2", True),
    ("agent-2", "publish", f"{P}/cloud/req/3", False),
    ("agent-2", "subscribe", f"{P}/cloud/rep/2", True),
    ("agent-2", "subscribe", f"{P}/cloud/rep/3", False),
    ("agent-2", "publish", f"{P}/cloud/row/2", False),  # rows are not on the link
    ("agent-2", "query", f"{P}/cloud/row/3", False),
    ("world", "publish", f"{P}/cloud/req/1", False),
    ("cloud", "subscribe", f"{P}/cloud/req/1", False),  # the cloud is the link's own router
]


@pytest.mark.parametrize(("who", "action", "key", "expected"), LINK_CASES)
def test_link_grant_table(who: str, action: str, key: str, expected: bool) -> None:
    cfg = load_config(None, {"fleet.n": str(N), "fleet.name": "f"})
    assert allowed(security.link_grants(cfg), who, action, key) is expected


# --------------------------------------------------------------------------- a secured router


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
        router = sup.start(
            "router",
            [
                "deploy.launch.router",
                "--listen",
                locator,
                "--secrets",
                str(creds.dir),
                "--ready-file",
                str(tmp / "router.ready"),
            ],
        )
        router.wait_ready(ready_file(tmp / "router.ready", router), DEADLINE)
        cloud = sup.start(
            "cloud",
            [
                "cloud",
                "--fleet",
                cfg.fleet.name,
                "--n",
                str(N),
                "--db",
                str(tmp / "cloud.db"),
                "--connect",
                locator,
                "--secrets",
                str(creds.dir),
                "--ready-file",
                str(tmp / "cloud.ready"),
            ],
        )
        cloud.wait_ready(ready_file(tmp / "cloud.ready", cloud), DEADLINE)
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
    router, link = security.router_locator(cfg), cfg.cloud_direct
    assert link.startswith("tls/" if creds.tls else "tcp/")
    secrets = ["--secrets", str(creds.dir)]
    with Supervisor(tmp / "logs") as sup:
        r = sup.start(
            "router",
            [
                "deploy.launch.router",
                "--listen",
                router,
                *secrets,
                "--ready-file",
                str(tmp / "router.ready"),
            ],
        )
        r.wait_ready(ready_file(tmp / "router.ready", r), DEADLINE)
        cloud = sup.start(
            "cloud",
            [
                "cloud",
                "--fleet",
                cfg.fleet.name,
                "--n",
                str(N),
                "--db",
                str(tmp / "cloud.db"),
                "--connect",
                router,
                "--access-listen",
                link,
                *secrets,
                "--ready-file",
                str(tmp / "cloud.ready"),
            ],
        )
        cloud.wait_ready(ready_file(tmp / "cloud.ready", cloud), DEADLINE)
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


# --------------------------------------------------------------------------- a whole fleet


@pytest.mark.integration
def test_fleet_with_auth_accesses_the_cloud(tmp_path: Path) -> None:
    """A secured fleet's agents access the cloud on its direct link, the only place the
    cloud serves their access channel when it has one."""
    cfg = fleet_config(2, zenoh__auth__enabled="true", fleet__kappa="1.0")
    with Fleet(cfg, tmp_path / "run", recording=False) as fleet:
        assert fleet.secrets == tmp_path / "run" / "secrets"
        ready = json.loads((tmp_path / "run" / "ready" / "cloud.json").read_text())
        assert ready["access"] == [cfg.cloud_direct] and cfg.cloud_direct
        end = time.monotonic() + 15.0
        while time.monotonic() < end and not all(
            len(fleet.observer.accesses.get(i, [])) >= 3 for i in (1, 2)
        ):
            fleet.pump(0.2)
        accesses = {i: len(fleet.observer.accesses.get(i, [])) for i in (1, 2)}
        poses = {i: len(fleet.observer.poses.get(i, [])) for i in (1, 2)}
        codes = fleet.stop()
    assert all(a >= 3 for a in accesses.values()), accesses
    assert all(n > 0 for n in poses.values()), poses
    assert all(c == 0 for c in codes.values()), codes

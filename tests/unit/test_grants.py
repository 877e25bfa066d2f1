"""The access-control tables (``deploy.base.security.grants`` and ``link_grants``), pure.

``allowed`` reads a table as Zenoh's router does (a grant's key expression must include the
message's key).  The ownership audit enumerates every key function of the wire schema: each
concrete key has exactly the writers it should, and a key added to ``deploy/base/wire.py``
without a row here fails the audit.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

from deploy.base import security, wire
from deploy.base.config import load_config

N = 3
P = "circumnav/f"
TWO_RADIOS = '[{name="a", agents=[1, 2]}, {name="b", agents=[3]}]'
WRITES = ("publish", "serve", "token")  # the actions that put data on a key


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


def config(**overrides: str) -> Any:
    return load_config(None, {"fleet.n": str(N), "fleet.name": "f", **overrides})


def table(**overrides: str) -> tuple[security.Grant, ...]:
    """The grants of fleet "f" with N agents and one radio (dotted-key overrides)."""
    return security.grants(config(**overrides))


GRANT_CASES = [
    # (identity, action, key, allowed) for N = 3, one radio serving every agent
    ("agent-2", "publish", f"{P}/cloud/row/2", False),  # rows are written on the channel only
    ("agent-2", "publish", f"{P}/cloud/row/3", False),
    ("agent-2", "query", f"{P}/cloud/row/3", False),  # rows are read on the channel only
    ("agent-2", "query", f"{P}/cloud/row/1", False),
    ("agent-2", "query", f"{P}/world/bearing/2", True),
    ("agent-2", "query", f"{P}/world/bearing/3", False),
    ("agent-2", "query", f"{P}/world/clock/3", False),
    ("agent-2", "publish", f"{P}/radio/cmd/2", True),
    ("agent-2", "publish", f"{P}/radio/cmd/1", False),
    ("agent-2", "publish", f"{P}/radio/status/2", False),
    ("agent-2", "publish", f"{P}/agent/telemetry/2", True),
    ("agent-2", "publish", f"{P}/agent/event/2", True),
    ("agent-2", "publish", f"{P}/agent/event/3", False),
    ("agent-2", "publish", f"{P}/mocap/pose/2", False),
    ("agent-2", "publish", f"{P}/metrics/cloud/main", False),
    ("agent-2", "publish", f"{P}/ring", False),
    ("agent-2", "serve", f"{P}/ring", False),
    ("agent-2", "serve", f"{P}/cloud/row/2", False),
    ("agent-2", "subscribe", f"{P}/mocap/pose/2", True),
    ("agent-2", "subscribe", f"{P}/mocap/pose/1", False),
    ("agent-2", "subscribe", f"{P}/radio/cmd/1", False),
    ("agent-2", "subscribe", f"{P}/radio/status/1", True),  # its neighbour follows the ring
    ("agent-2", "subscribe", f"{P}/ring", True),
    ("agent-2", "query", f"{P}/ring", True),
    ("agent-2", "token", f"{P}/alive/agent/2", True),
    ("agent-2", "token", f"{P}/alive/agent/3", False),
    ("agent-2", "watch", f"{P}/alive/agent/1", True),
    ("agent-2", "watch", f"{P}/alive/cloud/main", False),
    ("world", "publish", f"{P}/mocap/pose/1", True),
    ("world", "subscribe", f"{P}/mocap/pose/1", False),  # no real vehicle
    ("world", "serve", f"{P}/world/bearing/3", True),
    ("world", "serve", f"{P}/cloud/row/1", False),
    ("world", "publish", f"{P}/ring", False),
    ("world", "subscribe", f"{P}/ring", True),
    ("cloud", "serve", f"{P}/cloud/row/1", True),
    ("cloud", "subscribe", f"{P}/cloud/row/3", False),  # the row queryable is read-only
    ("cloud", "publish", f"{P}/mocap/pose/1", False),
    ("cloud", "publish", f"{P}/ring", True),
    ("cloud", "serve", f"{P}/ring", True),
    ("cloud", "watch", f"{P}/alive/agent/3", True),  # the ring's membership
    ("cloud", "token", f"{P}/alive/agent/3", False),
    ("radio-radio0", "publish", f"{P}/radio/status/3", True),
    ("radio-radio0", "publish", f"{P}/mocap/pose/3", False),  # pose_source = "mocap"
    ("radio-radio0", "publish", f"{P}/radio/cmd/1", False),
    ("radio-radio0", "subscribe", f"{P}/radio/cmd/1", True),
    ("radio-radio0", "subscribe", f"{P}/ring", True),
    ("observer", "subscribe", f"{P}/mocap/pose/1", True),
    ("observer", "query", f"{P}/cloud/row/2", True),
    ("observer", "query", f"{P}/ring", True),
    ("observer", "publish", f"{P}/cloud/row/2", False),
    ("observer", "publish", f"{P}/mocap/pose/1", False),
    ("router", "publish", f"{P}/cloud/row/2", False),
    # the access channel: each agent on its own, the cloud on all
    ("agent-2", "publish", f"{P}/cloud/req/2", True),
    ("agent-2", "publish", f"{P}/cloud/req/3", False),
    ("agent-2", "subscribe", f"{P}/cloud/rep/2", True),
    ("agent-2", "subscribe", f"{P}/cloud/rep/3", False),
    ("agent-2", "subscribe", f"{P}/cloud/req/3", False),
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


def test_a_radio_hears_only_the_agents_it_serves() -> None:
    two = table(radios=TWO_RADIOS)
    assert allowed(two, "radio-a", "subscribe", f"{P}/radio/cmd/2")
    assert not allowed(two, "radio-a", "subscribe", f"{P}/radio/cmd/3")
    assert not allowed(two, "radio-a", "publish", f"{P}/radio/status/3")
    assert allowed(two, "radio-b", "publish", f"{P}/radio/status/3")
    assert not allowed(two, "radio-b", "publish", f"{P}/metrics/radio/a")


def test_real_vehicles_poses_come_from_the_labs_mocap() -> None:
    real = {"vehicles.real": '[{agent=1, uri="udpout:127.0.0.1:14550"}]'}
    lab = table(**real)
    assert allowed(lab, "mocap", "publish", f"{P}/mocap/pose/1")
    assert not allowed(lab, "mocap", "publish", f"{P}/mocap/pose/2")
    assert not allowed(lab, "world", "publish", f"{P}/mocap/pose/1")
    assert allowed(lab, "world", "subscribe", f"{P}/mocap/pose/1")
    assert allowed(lab, "world", "publish", f"{P}/mocap/pose/2")
    assert security.MOCAP in security.identities(config(**real))
    assert security.MOCAP not in security.identities(config())


def expected_writers(key: str) -> set[str]:
    """Who may put data on concrete ``key`` of fleet "f" (N = 3, radio "a" serves 1 and 2,
    "b" serves 3): the one owner of every key of the wire schema."""
    radio = {1: "radio-a", 2: "radio-a", 3: "radio-b"}
    chunks = key.removeprefix(P + "/").split("/")
    last = chunks[-1]
    owner = {
        ("cloud", "req"): lambda: f"agent-{last}",
        ("cloud", "rep"): lambda: "cloud",
        ("cloud", "row"): lambda: "cloud",
        ("mocap", "pose"): lambda: "world",
        ("world", "bearing"): lambda: "world",
        ("world", "clock"): lambda: "world",
        ("radio", "cmd"): lambda: f"agent-{last}",
        ("radio", "status"): lambda: radio[int(last)],
        ("agent", "telemetry"): lambda: f"agent-{last}",
        ("agent", "event"): lambda: f"agent-{last}",
        ("metrics", "cloud"): lambda: "cloud",
        ("metrics", "world"): lambda: "world",
        ("metrics", "radio"): lambda: f"radio-{last}",
        ("alive", "agent"): lambda: f"agent-{last}",
        ("alive", "cloud"): lambda: "cloud",
        ("alive", "world"): lambda: "world",
        ("alive", "radio"): lambda: f"radio-{last}",
        ("ring",): lambda: "cloud",
    }
    return {owner[tuple(chunks[:2])]()}


PER_AGENT = (
    "row_key",
    "request_key",
    "reply_key",
    "pose_key",
    "bearing_key",
    "clock_key",
    "cmd_key",
    "status_key",
    "telemetry_key",
    "event_key",
)
AUDITED = {*PER_AGENT, "alive_key", "metrics_key", "ring_key", "agent_of_key"}  # the last parses


def test_the_audit_covers_every_key_of_the_wire_schema() -> None:
    unknown = sorted({n for n in dir(wire) if n.endswith("_key")} - AUDITED)
    assert not unknown, f"keys of deploy/base/wire.py with no owner in this audit: {unknown}"


def every_key() -> list[str]:
    """One concrete key per agent (or role) of every key function in the wire schema."""
    keys = [getattr(wire, f)(P, i) for f in PER_AGENT for i in range(1, N + 1)]
    roles = [("agent", str(i)) for i in range(1, N + 1)]
    roles += [("cloud", "main"), ("world", "main"), ("radio", "a"), ("radio", "b")]
    keys += [wire.alive_key(P, r, n) for r, n in roles]
    keys += [wire.metrics_key(P, r, n) for r, n in roles if r != "agent"]
    return [*keys, wire.metrics_key(P, "world", "vehicle-1"), wire.ring_key(P)]


@pytest.mark.parametrize("key", every_key())
def test_every_key_has_only_its_owner_as_writer(key: str) -> None:
    cfg = config(radios=TWO_RADIOS)
    grants = security.grants(cfg)
    writers = {
        who for who in security.identities(cfg) for a in WRITES if allowed(grants, who, a, key)
    }
    assert writers == expected_writers(key)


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


def test_security_is_on_by_default_and_off_only_by_a_setting() -> None:
    assert security.secured(config()) and security.insecure_warning(config()) is None
    off = config(**{"zenoh.auth.enabled": "false"})
    warning = security.insecure_warning(off)
    assert not security.secured(off) and warning is not None
    assert warning.startswith("warning: security is off (zenoh.auth.enabled = false")
    assert "tcp/127.0.0.1:7447" in warning and "tcp/127.0.0.1:7448" in warning
    tls_only = config(**{"zenoh.auth.enabled": "false", "zenoh.tls.enabled": "true"})
    assert security.secured(tls_only)  # mutual TLS: identities by certificate
    no_ids = {
        "zenoh.auth.enabled": "false",
        "zenoh.tls.enabled": "true",
        "zenoh.tls.mutual": "false",
    }
    assert "TLS without client identities" in str(security.insecure_warning(config(**no_ids)))


def test_the_direct_links_credentials(tmp_path: Path) -> None:
    """Its dictionary holds the agents' lines of the router's and nothing else; without a
    direct link there is no link file, and asking for it says why."""
    creds = security.make_credentials(config(), tmp_path / "with")
    users = [line.split(":")[0] for line in creds.link_dictionary_file.read_text().splitlines()]
    assert users == [security.agent_identity(i) for i in range(1, N + 1)]
    assert set(creds.link_dictionary_file.read_text().splitlines()) < set(
        creds.dictionary_file.read_text().splitlines()
    )
    extras = security.load_cloud_link_extras(creds.dir)
    subjects = [s["id"] for s in extras["access_control"]["subjects"]]
    assert subjects == users
    creds = security.make_credentials(config(**{"cloud.listen": '""'}), tmp_path / "without")
    with pytest.raises(ValueError, match="without the cloud's direct link"):
        security.load_cloud_link_extras(creds.dir)


LINK_CASES = [
    ("agent-2", "publish", f"{P}/cloud/req/2", True),
    ("agent-2", "publish", f"{P}/cloud/req/3", False),
    ("agent-2", "subscribe", f"{P}/cloud/rep/2", True),
    ("agent-2", "subscribe", f"{P}/cloud/rep/3", False),
    ("agent-2", "subscribe", f"{P}/cloud/req/3", False),
    ("agent-2", "subscribe", f"{P}/ring", True),
    ("agent-2", "publish", f"{P}/ring", False),
    ("agent-2", "publish", f"{P}/cloud/row/2", False),  # rows are not on the link
    ("agent-2", "query", f"{P}/cloud/row/3", False),
    ("world", "publish", f"{P}/cloud/req/1", False),
    ("observer", "subscribe", f"{P}/cloud/rep/1", False),
    ("cloud", "subscribe", f"{P}/cloud/req/1", False),  # the cloud is the link's own router
]


@pytest.mark.parametrize(("who", "action", "key", "expected"), LINK_CASES)
def test_link_grant_table(who: str, action: str, key: str, expected: bool) -> None:
    assert allowed(security.link_grants(config()), who, action, key) is expected

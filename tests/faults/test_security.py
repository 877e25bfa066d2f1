"""Security by default (docs/SECURITY.md): a fleet of the default config and what it refuses.

``Fleet(cfg)`` of the default config (``zenoh.auth`` on) refuses a client without credentials
on the router and on the cloud's direct link, listens nowhere else, and does not let agent 2,
with its own credentials, write another agent's row, a pose, the ring, or the commands of a
radio that does not serve it (nor agent 1's, of the radio that does); ``circumnav status``
finds the run's credentials in its run folder; ``circumnav up`` warns when security is off.
The auth / TLS / mTLS variants on a bare router and cloud are in ``test_security_variants.py``,
the grant tables, pure, in ``tests/unit/test_grants.py``.  Loopback, ports per test.
"""

from __future__ import annotations

import contextlib
import json
import queue
import socket
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import psutil
import pytest
import zenoh

from agent.core.row import CloudRow
from deploy.base import security, wire
from deploy.base.config import DeployConfig
from deploy.base.security import OBSERVER, WORLD, agent_identity
from deploy.base.session import client_config, cloud_link_config, direct, open_session
from deploy.launch import status
from deploy.launch.up import Fleet
from tests.integration.conftest import fleet_config

pytestmark = pytest.mark.small_fleet

N = 3
TIMEOUT = 2.0  # Zenoh get timeout [s]
DEADLINE = 10.0  # [s]
QUIET_S = 1.0  # how long a denied effect is watched for [s]; allowed ones show in ~10 ms

# --------------------------------------------------------------------------- the default fleet

RADIOS = '[{name="a", agents=[1, 2]}, {name="b", agents=[3]}]'  # radio b does not serve agent 2
MARK = 10**12  # the sequence number / request id of every forged message


@dataclass
class Flying:
    """A fleet of the default config in flight, and what its observer identity hears."""

    fleet: Fleet
    cfg: DeployConfig
    heard: queue.SimpleQueue[tuple[str, Any]]

    @property
    def p(self) -> str:
        return self.cfg.key_prefix

    def drain(self) -> list[tuple[str, Any]]:
        out = []
        while not self.heard.empty():
            out.append(self.heard.get())
        return out


@pytest.fixture(scope="module")
def flying(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Flying]:
    """``Fleet(cfg)`` of the default config (two radios, on loopback ports); a second session
    as the observer keeps every decodable sample under the fleet's prefix."""
    cfg = fleet_config(N, radios=RADIOS, fleet__kappa="1.0")
    assert cfg.zenoh.auth.enabled and security.secured(cfg)  # the default, not an override
    heard: queue.SimpleQueue[tuple[str, Any]] = queue.SimpleQueue()

    def keep(sample: Any) -> None:
        with contextlib.suppress(wire.WireError):
            heard.put((str(sample.key_expr), wire.decode(sample.payload.to_bytes())))

    run_dir = tmp_path_factory.mktemp("default") / "run"
    with Fleet(cfg, run_dir, recording=False) as fleet:
        conf = client_config([security.router_locator(cfg)], (fleet.secrets, OBSERVER))
        with open_session(conf, DEADLINE) as obs:
            sub = obs.declare_subscriber(f"{cfg.key_prefix}/**", direct(keep))
            yield Flying(fleet, cfg, heard)
            sub.undeclare()


@pytest.mark.integration
def test_default_fleet_is_secured_and_accesses_the_cloud_on_its_direct_link(
    flying: Flying,
) -> None:
    fleet, cfg = flying.fleet, flying.cfg
    assert fleet.secrets == fleet.run_dir / "secrets"
    assert json.loads((fleet.secrets / "credentials.json").read_text())["auth"] is True
    ready = json.loads((fleet.run_dir / "ready" / "cloud.json").read_text())
    assert ready["access"] == [cfg.cloud_direct] and cfg.cloud_direct
    end = time.monotonic() + 15.0
    while time.monotonic() < end and not all(
        len(fleet.observer.accesses.get(i, [])) >= 2 for i in range(1, N + 1)
    ):
        fleet.pump(0.2)
    accesses = {i: len(fleet.observer.accesses.get(i, [])) for i in range(1, N + 1)}
    assert all(a >= 2 for a in accesses.values()), accesses


@pytest.mark.integration
def test_plain_client_opens_no_session_on_the_router_or_the_direct_link(flying: Flying) -> None:
    for conf in (
        client_config([security.router_locator(flying.cfg)]),
        cloud_link_config([flying.cfg.cloud_direct]),
    ):
        with pytest.raises(zenoh.ZError):
            zenoh.open(conf).close()


@pytest.mark.integration
def test_default_fleet_listens_only_on_its_endpoints(flying: Flying) -> None:
    """No scouting, gossip or admin listener: the only TCP listeners are the router and the
    cloud's direct link, and every UDP socket (MAVLink) is bound to loopback."""
    cfg = flying.cfg
    port = {
        k: int(e.rsplit(":", 1)[1])
        for k, e in (("router", cfg.zenoh.router), ("cloud", cfg.cloud.listen))
    }
    listening, udp = set(), set()
    for name, child in flying.fleet.sup.children.items():
        for c in psutil.Process(child.pid).net_connections("inet"):
            if c.status == psutil.CONN_LISTEN:
                listening.add((name, c.laddr.ip, c.laddr.port))
            elif c.type == socket.SOCK_DGRAM:
                udp.add((name, c.laddr.ip))
    assert listening == {(k, "127.0.0.1", v) for k, v in port.items()}
    assert udp and all(ip == "127.0.0.1" for _, ip in udp), udp


def forgeries(p: str, t: float) -> list[tuple[str, Any]]:
    """What agent 2 tries to write with its own credentials, none of it its own: agent 3's
    access channel (a row 3 with τ far ahead), row 3's key, a pose, the commands of radio b
    (which serves only agent 3) and agent 1's (radio a serves agent 2 too), the ring."""
    far = CloudRow(3, t + 1e6, (1.0, 0.0), 5.0, t + 2e6)
    return [
        (wire.request_key(p, 3), wire.RowUpload(MARK, far)),
        (wire.row_key(p, 3), far),
        (wire.pose_key(p, 3), wire.Pose(3, t, 9.0, 9.0, 1.0, MARK)),
        (wire.cmd_key(p, 3), wire.VelocityCommand(3, t, 1.5, 0.0, 0.0, MARK, t)),
        (wire.cmd_key(p, 1), wire.VelocityCommand(1, t, 1.5, 0.0, 0.0, MARK, t)),
        (wire.ring_key(p), wire.RingState(MARK, (2,))),
    ]


def forged(key_and_msg: tuple[str, Any]) -> bool:
    """A sample of :func:`forgeries` (real traffic never carries :data:`MARK`)."""
    msg = key_and_msg[1]
    return any(getattr(msg, f, None) == MARK for f in ("seq", "req", "version")) or (
        isinstance(msg, CloudRow | wire.RowUpload) and _tau(msg) > 1e5
    )


def _tau(msg: CloudRow | wire.RowUpload) -> float:
    return msg.tau if isinstance(msg, CloudRow) else msg.row.tau


@pytest.mark.integration
def test_agent_cannot_write_what_it_does_not_own(flying: Flying) -> None:
    """Agent 2's credentials, on the router and on the direct link: every forgery is dropped
    (the observer, which hears everything the router passes, never hears one, and row 3 stays
    agent 3's); the control, agent 2's own telemetry from the same session, is heard."""
    fleet, cfg, p = flying.fleet, flying.cfg, flying.p
    me = (fleet.secrets, agent_identity(2))
    with (
        open_session(client_config([security.router_locator(cfg)], me), DEADLINE) as via_router,
        open_session(cloud_link_config([cfg.cloud_direct], me), DEADLINE) as on_link,
    ):
        flying.drain()
        mine = wire.AgentTelemetry(2, 0.0, 99.0, 99.0, 0.0, 0.0, 0.0, -1.0, MARK, 0)
        end, seen = time.monotonic() + QUIET_S, []
        while time.monotonic() < end or not any(k == wire.telemetry_key(p, 2) for k, _ in seen):
            assert time.monotonic() < end + DEADLINE, "agent 2's own telemetry never arrived"
            t = fleet.mission_time()
            for key, msg in forgeries(p, t):
                for s in (via_router, on_link):
                    s.put(key, wire.encode(msg))
            via_router.put(wire.telemetry_key(p, 2), wire.encode(mine))
            fleet.pump(0.05)
            seen += [km for km in flying.drain() if forged(km) or km[1] == mine]
    assert [km for km in seen if km[1] != mine] == []
    rows = status.collect(cfg, TIMEOUT, fleet.secrets)["rows"]
    assert 3 in rows, rows  # the cloud answered: row 3 is agent 3's, or not written yet
    assert rows[3] is None or rows[3].tau < fleet.mission_time() + 1.0, rows


@pytest.mark.integration
def test_identities_read_what_they_need(flying: Flying) -> None:
    """The reads the ACL must let through: the cloud and every agent see every agent's
    liveliness (the ring's membership; an agent's neighbour follows the ring), every
    process gets the ring, the observer the rows."""
    fleet, cfg, p = flying.fleet, flying.cfg, flying.p
    agents = {f"agent/{i}" for i in range(1, N + 1)}

    def session(identity: str) -> Any:
        conf = client_config([security.router_locator(cfg)], (fleet.secrets, identity))
        return open_session(conf, DEADLINE)

    for who, watches, reads_ring in (
        (security.CLOUD, True, False),  # it serves the ring
        (agent_identity(2), True, True),
        (security.radio_identity("b"), False, True),
        (WORLD, False, True),
    ):
        with session(who) as s:
            if watches:
                tokens = s.liveliness().get(wire.alive_key(p, "agent", "*"), timeout=TIMEOUT)
                seen = {str(r.ok.key_expr).removeprefix(f"{p}/alive/") for r in tokens if r.ok}
                assert seen == agents, (who, seen)
            if reads_ring:
                got = [r.ok for r in s.get(wire.ring_key(p), timeout=TIMEOUT) if r.ok is not None]
                assert got, f"{who} got no ring"
                assert isinstance(wire.decode(got[0].payload.to_bytes()), wire.RingState)
    rows = status.collect(cfg, TIMEOUT, fleet.secrets)["rows"]
    assert sorted(rows) == list(range(1, N + 1)), rows


@pytest.mark.integration
def test_status_finds_the_runs_credentials_in_its_run_folder(
    flying: Flying, capsys: pytest.CaptureFixture[str]
) -> None:
    from deploy.cli import main

    run_dir = flying.fleet.run_dir
    assert main(["status", str(run_dir)]) == 0
    out = capsys.readouterr().out
    assert f"fleet {flying.cfg.fleet.name} (N = {N})" in out and "cloud/main" in out, out
    assert main(["status", str(run_dir / "config.toml")]) == 0  # beside its secrets/
    assert "cloud/main" in capsys.readouterr().out
    given = ["--set", f'zenoh.router="{flying.cfg.zenoh.router}"', "--timeout", "0.5"]
    assert main(["status", *given]) == 1  # no credentials: one line says what to give
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "--secrets RUN/secrets" in err, err
    assert "Traceback" not in err and "ZError" not in err


def test_up_warns_when_security_is_off(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """The warning comes before anything starts, and only with ``zenoh.auth.enabled = false``."""

    def refuse(*_: object, **__: object) -> None:
        raise RuntimeError("nothing is started in this test")

    for auth, warns in (("true", False), ("false", True)):
        fleet = Fleet(fleet_config(2, zenoh__auth__enabled=auth), tmp_path / auth, recording=False)
        monkeypatch.setattr(Fleet, "_start", refuse)
        with pytest.raises(RuntimeError, match="nothing is started"):
            fleet.start()
        err = capsys.readouterr().err
        assert ("warning: security is off" in err) is warns, err
        assert (fleet.secrets is not None) is not warns

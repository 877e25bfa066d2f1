"""Plausibility at the boundaries (deploy.base.plausibility): the pure checks table by table,
the ω bound against every row the real controller writes, and each receiver -- the cloud's
Repository, the agent's shell, the radio bridge -- refusing, counting and never storing a
message from the future, so that the real ones after it are taken."""

from __future__ import annotations

import math
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from agent.core.agent import AgentCore
from agent.core.geometry import TWO_PI
from agent.core.params import ControlParams
from agent.core.row import CloudRow
from agent.shell import AgentShell
from cloud.service import Repository, Settings, row_check
from cloud.store import RowStore
from cloud.table import RowTable
from deploy.base import wire
from deploy.base.config import load_config
from deploy.base.plausibility import (
    REASONS,
    Refusals,
    command_refusal,
    omega_max,
    pose_refusal,
    row_refusal,
    speed_limit,
)
from deploy.base.ports import fleet_ports

KAPPA, ALPHA = 0.2, 0.4
W_MAX = omega_max(KAPPA, ALPHA)  # 1.3366 rad/s
SKEW = 0.5
NOW = 10.0


def row(tau: float = NOW, omega: float = 0.5, tau_next: float | None = None) -> CloudRow:
    return CloudRow(1, tau, (0.0, 1.0), omega, tau + 1.0 if tau_next is None else tau_next)


# --------------------------------------------------------------------------- pure checks


def test_omega_max_is_kappa_alpha_plus_two_pi() -> None:
    assert pytest.approx(KAPPA * (ALPHA + 2 * math.pi), rel=1e-8) == W_MAX
    assert KAPPA * (ALPHA + 2 * math.pi) <= W_MAX  # round-off on the allowed side


@pytest.mark.parametrize(
    ("r", "now", "reason", "names"),
    [
        (row(), NOW, None, ()),
        (row(tau=NOW + SKEW), NOW, None, ()),  # exactly the skew ahead: allowed
        (row(tau=NOW + SKEW + 1e-3), NOW, "future_tau", ("tau = 10.501",)),
        (row(tau=1e9), NOW, "future_tau", ("tau = 1000000000.0", "max_skew_s = 0.5")),
        (row(tau=1e9), None, None, ()),  # no clock: tau not checked
        (row(tau_next=NOW), NOW, None, ()),  # the t = 0 row: tau_next = tau
        (row(tau_next=NOW - 0.1), NOW, "tau_next_before_tau", ("tau_next = 9.9",)),
        (row(omega=0.0), NOW, None, ()),  # the separation guard's hold
        (row(omega=W_MAX), NOW, None, ()),
        (row(omega=5.0), NOW, "omega_range", ("omega = 5.0", "1.33")),
        (row(omega=-0.01), NOW, "omega_range", ("omega = -0.01",)),
        (CloudRow(1, NOW, (0.6, 0.6), 0.5, NOW + 1), NOW, "not_unit", ("phi_hat = (0.6, 0.6)",)),
    ],
)
def test_row_refusal(r: CloudRow, now: float | None, reason: str | None, names: tuple) -> None:
    got = row_refusal(r, now, SKEW, W_MAX)
    assert (got and got.reason) == reason
    if got is not None:
        assert got.reason in REASONS and "row of agent 1" in got.detail
        for text in names:
            assert text in got.detail


def pose(t: float) -> wire.Pose:
    return wire.Pose(4, t, 1.0, 0.0, 1.0, 7)


def cmd(t: float = NOW, v: tuple[float, float, float] = (0.5, 0.0, 0.0), pose_t: float = NOW):
    return wire.VelocityCommand(2, t, *v, 9, pose_t)


def test_pose_refusal() -> None:
    assert pose_refusal(pose(NOW + SKEW), NOW, SKEW) is None
    assert pose_refusal(pose(NOW - 100.0), NOW, SKEW) is None  # late is not implausible
    got = pose_refusal(pose(1e9), NOW, SKEW)
    assert got is not None and got.reason == "future_pose"
    assert "pose of agent 4" in got.detail and "t = 1000000000.0" in got.detail


LIMIT = speed_limit(2.0, 0.5)  # 3 m/s


def test_the_speed_limit_is_the_vehicles_or_what_8b_asks_for() -> None:
    assert speed_limit(2.0, 0.5, 1.34) == pytest.approx(3.0)  # the default fleet: v_max binds
    u_max = 1.0 * omega_max(1.0, 0.5)  # D* κ(α + 2π) of the fault suite's fleet, 6.78 m/s
    assert speed_limit(2.0, 0.5, u_max) == pytest.approx(1.5 * u_max)
    assert command_refusal(cmd(v=(6.7, 0.0, 1.0)), NOW, SKEW, speed_limit(2.0, 0.5, u_max)) is None


@pytest.mark.parametrize(
    ("c", "reason", "text"),
    [
        (cmd(), None, ""),
        (cmd(v=(2.4, 0.0, 1.8)), None, ""),  # |v| = 3.0: at the limit
        (cmd(v=(2.4, 0.0, 1.81)), "too_fast", "vz = 1.81"),
        (cmd(v=(0.0, -20.0, 0.0)), "too_fast", "vy = -20.0"),
        (cmd(t=1e9), "future_command", "t = 1000000000.0"),
        (cmd(pose_t=NOW + 2.0), "future_command", "pose_t = 12.0"),
    ],
)
def test_command_refusal(c: wire.VelocityCommand, reason: str | None, text: str) -> None:
    assert pytest.approx(3.0) == LIMIT
    got = command_refusal(c, NOW, SKEW, LIMIT)
    assert (got and got.reason) == reason
    if got is not None:
        assert "command of agent 2" in got.detail and text in got.detail


def test_refusals_are_counted_each_and_logged_at_a_bounded_rate() -> None:
    log = Refusals(period=1.0)
    r = row_refusal(row(tau=1e9), NOW, SKEW, W_MAX)
    assert r is not None
    lines = [log.add(NOW + 0.01 * k, r) for k in range(250)]  # 2.5 s at 100 Hz
    said = [x for x in lines if x is not None]
    assert len(said) == 3 and lines[0] == f"refused {r}"
    assert "(and 99 more refused since the last report)" in said[1]
    assert log.as_dict() == {"future_tau": 250} and log.total == 250


# --------------------------------------------------------------------------- the ω bound


def measure(core: AgentCore, t: float, theta: float) -> tuple[float, float]:
    """Put agent on the unit circle about the origin at angle theta and measure at t."""
    y = (math.cos(theta), math.sin(theta))
    core.on_measurement(t, y, (-y[0], -y[1]))
    return y


@pytest.mark.parametrize("rule", ["A", "B", "C"])
@pytest.mark.parametrize("guard", [0.0, 0.3])
def test_every_row_the_controller_writes_is_plausible(rule: str, guard: float) -> None:
    """Random neighbour rows within the bound (any φ̂, ω in [0, κ(α + 2π)]), random poses:
    every row agent 1's core uploads passes :func:`row_refusal` at its own clock, so the
    bound refuses no honest agent (Rule C's (C0) and the separation guard included)."""
    params = ControlParams(n=5, kappa=KAPPA, alpha=ALPHA, rule=rule, min_separation=guard)  # type: ignore[arg-type]
    core = AgentCore(1, params)
    rng = np.random.default_rng(7)
    t = 0.0
    y = measure(core, t, 0.0)
    first = core.initial_row(t, y)
    assert row_refusal(first, t, SKEW, W_MAX) is None
    omegas = []
    for _ in range(400):
        t += float(rng.uniform(0.001, 0.5))
        theta = float(rng.uniform(0.0, TWO_PI))
        y = measure(core, t, theta)
        phi = float(rng.uniform(0.0, TWO_PI))
        tau_j = t - float(rng.uniform(0.0, 1.0))
        w_j = float(rng.choice([0.0, W_MAX, rng.uniform(0.0, W_MAX)]))
        nb = CloudRow(2, tau_j, (math.cos(phi), math.sin(phi)), w_j, tau_j + rng.uniform(0, 2))
        up = core.on_access(t, y, nb).upload
        assert row_refusal(up, t, SKEW, W_MAX) is None, up
        omegas.append(up.omega)
    assert max(omegas) > KAPPA * (ALPHA + math.pi)  # the range was explored
    if guard:
        assert min(omegas) == 0.0  # and the guard held at times


# --------------------------------------------------------------------------- the cloud


def upload(repo: Repository, r: CloudRow, req: int) -> wire.WriteAck:
    out = repo.request(wire.request_key(P, r.agent), wire.encode(wire.RowUpload(req, r)))
    assert out is not None
    ack = wire.decode(out[1], wire.CloudReply).body
    assert isinstance(ack, wire.WriteAck)
    return ack


P = wire.prefix("t")


def test_the_cloud_refuses_a_row_from_the_future_and_takes_the_real_ones(tmp_path: Path) -> None:
    """τ = 1e9 for agent 1 is refused with an error reply naming the reason and never stored,
    so the real uploads after it are not "stale"; ω = 5 and τ_next < τ are refused alike."""
    epoch = time.time() - 20.0  # mission time about 20 s
    settings = Settings("t", 3, tmp_path / "c.sqlite", mission=epoch, max_skew_s=SKEW)
    settings = Settings(**{**_fields(settings), "omega_max": W_MAX})
    with RowStore(settings.db) as store:
        repo = Repository(P, RowTable(3), store, row_check(settings))
        ack = upload(repo, row(tau=1e9), 1)
        assert (ack.accepted, ack.reason) == (False, "future_tau")
        for k, tau in enumerate((19.0, 19.5, 20.0)):
            ack = upload(repo, row(tau=tau), 2 + k)
            assert (ack.accepted, ack.reason) == (True, "stored")
        assert upload(repo, row(tau=20.1, omega=5.0), 9).reason == "omega_range"
        assert upload(repo, row(tau=20.2, tau_next=20.0), 10).reason == "tau_next_before_tau"
        assert upload(repo, row(tau=20.3), 11).accepted  # later real rows still taken
        repo.commit()
        counts = repo.counters()
        assert store.load_all()[1].tau == 20.3
    assert counts["rejected.future_tau"] == 1
    assert counts["rejected.omega_range"] == counts["rejected.tau_next_before_tau"] == 1
    assert counts["rejected.stale"] == 0 and counts["accepted"] == 4


def _fields(s: Settings) -> dict[str, Any]:
    return {name: getattr(s, name) for name in s.__dataclass_fields__}


def test_a_cloud_without_a_mission_clock_still_checks_omega(tmp_path: Path) -> None:
    settings = Settings("t", 3, tmp_path / "c.sqlite", omega_max=W_MAX)  # no --epoch
    with RowStore(settings.db) as store:
        repo = Repository(P, RowTable(3), store, row_check(settings))
        assert upload(repo, row(tau=1e9), 1).accepted  # τ cannot be judged without a clock
        assert upload(repo, row(tau=2e9, omega=5.0), 2).reason == "omega_range"


# --------------------------------------------------------------------------- the agent


class Sink:
    """A transport that keeps what the shell sends."""

    def __init__(self) -> None:
        self.events: list[wire.AgentEvent] = []

    def publish_event(self, msg: wire.AgentEvent) -> None:
        self.events.append(msg)

    def __getattr__(self, name: str) -> Any:
        return lambda *args: None


def test_the_agent_refuses_a_pose_from_the_future_and_takes_the_real_ones() -> None:
    """A forged pose t = 1e9 with a huge seq is refused, counted and reported once; it does not
    become the newest pose, so every real pose after it is used."""
    sink = Sink()
    shell = AgentShell(4, ControlParams(n=5), sink, max_skew=SKEW, start_time=1e12)
    forged = wire.Pose(4, 1e9, 9.0, 9.0, 1.0, 2**62)
    assert not shell.takes_pose(forged, NOW)
    for k in range(50):
        shell.on_pose(NOW + 0.01 * k, forged)
    for k in range(1, 101):
        t = NOW + 0.01 * k
        shell.on_pose(t, wire.Pose(4, t, 1.0, 0.0, 1.0, k))
    assert shell.counters.poses == 100 and shell.counters.stale_poses == 0
    assert shell.metrics()["refused"] == {"future_pose": 50}
    said = [e for e in sink.events if e.kind == "refused"]
    assert len(said) == 1 and "t = 1000000000.0" in said[0].detail


# --------------------------------------------------------------------------- the radio


def test_the_radio_refuses_commands_from_the_future_or_too_fast() -> None:
    """Counted by reason in the bridge's metrics; a forged command with a huge seq does not make
    the real ones old to the watchdog."""
    from deploy.base.inbox import Inbox
    from radio import reports
    from radio.bridge import Bridge
    from radio.bridge import Settings as RadioSettings

    cfg = load_config(None, {"fleet.n": "2", **fleet_ports(2).overrides()})
    bridge = Bridge(RadioSettings(cfg, "radio0", time.time()), lambda k, p: None, Inbox())
    try:
        now, latest = bridge.clock(), {}  # type: ignore[var-annotated]
        forged = [
            wire.VelocityCommand(1, 1e9, 0.1, 0.0, 0.0, 2**62, 1e9),
            wire.VelocityCommand(1, now, 9.0, 0.0, 0.0, 2**62, now),  # 9 m/s > 1.5 * 2 m/s
        ]
        for c in forged:
            bridge.on_command(1, wire.encode(c), now, latest)
        assert latest == {}
        real = wire.VelocityCommand(1, now, 0.5, 0.0, 0.0, 5, now)
        bridge.on_command(1, wire.encode(real), now, latest)
        assert latest[1][1] == real and not bridge.by_agent[1].watchdog.is_old(real.seq)
        values = reports.metrics(bridge)
        assert values["commands.refused.future_command"] == values["commands.refused.too_fast"] == 1
        assert len(values) <= wire.METRICS_MAX
    finally:
        bridge.close()

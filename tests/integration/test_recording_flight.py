"""A short recorded flight of real processes on loopback, one agent killed on the way: the
merged ``recording.rrd``, read back with rerun's own reader, holds what a user debugs with
(each agent's x̂, bearings and D* circle, τ_next; the true circle; each vehicle's mode, armed
and link state; the ring's changes; the supervisor's death and restart), on the mission
timeline; ``circumnav view RUN --print`` lists them."""

from __future__ import annotations

import os
import signal
import time

import pytest

from deploy import cli
from deploy.launch import view
from deploy.launch.up import Fleet
from tests.integration.conftest import fleet_config

pytestmark = [
    pytest.mark.integration,
    pytest.mark.fleet,  # agent 3 is killed at t = 3 s: the fleet must be up by t = 0
    pytest.mark.skipif(view.rerun_exe() is None, reason="no rerun executable"),
]
N = 3
KILL_AT_S = 3.0  # mission time of agent 3's SIGKILL [s]
END_S = 8.0  # the flight's end [s, mission time]
RESTART_S = 20.0  # agent 3 is expected back within this [s of wall time]


@pytest.fixture(scope="module")
def flown(tmp_path_factory):
    cfg = fleet_config(
        N,
        fleet__kappa="1.0",
        fleet__alpha="0.5",
        vehicles__model="single_integrator",
        membership__grace_s="0.2",  # shorter than the restart's back-off: the ring changes
    )
    run_dir = tmp_path_factory.mktemp("recorded") / "run"
    with Fleet(cfg, run_dir, recording=True) as fleet:
        while fleet.mission_time() < KILL_AT_S:
            fleet.pump(0.2)
        os.kill(fleet.sup.children["agent-3"].pid, signal.SIGKILL)
        deadline = time.monotonic() + RESTART_S
        while not fleet.watch.restarts and time.monotonic() < deadline:
            fleet.pump(0.2)
        while fleet.mission_time() < END_S:
            fleet.pump(0.2)
        codes = fleet.stop()
        metrics = fleet.write_results(codes)
    return run_dir, metrics


def test_the_recording_holds_what_a_user_debugs_with(flown):
    run_dir, metrics = flown
    assert [r["role"] for r in metrics["supervision"]["restarts"]] == ["agent-3"]
    entities = view.summarize(run_dir / "recording.rrd")
    for i in range(1, N + 1):
        for path, kind in (
            (f"/agents/{i}/x_hat", "Points3D"),
            (f"/agents/{i}/sight", "LineStrips3D"),
            (f"/agents/{i}/bearing", "Arrows3D"),
            (f"/agents/{i}/circle", "LineStrips3D"),
            (f"/tau_next/{i}", "Scalars"),
            (f"/omega/{i}", "Scalars"),
            (f"/vehicles/{i}/armed", "Scalars"),
            (f"/vehicles/{i}/offboard", "Scalars"),
            (f"/vehicles/{i}/link_ok", "Scalars"),
            (f"/vehicles/{i}/stream", "Scalars"),
            (f"/vehicles/{i}/status", "TextLog"),
        ):
            assert path in entities, path
            assert entities[path].archetypes == {kind}, path
            assert entities[path].t_max <= END_S + 5.0, path  # on the mission timeline
        assert entities[f"/agents/{i}/x_hat"].rows >= 2  # measured again after the first
        assert entities[f"/tau_next/{i}"].t_max > KILL_AT_S
    # agent 3 before its death (the killed process's part) and after its restart
    assert (run_dir / "rrd" / "agent-3.rrd").exists() and (
        run_dir / "rrd" / "agent-3.1.rrd"
    ).exists()
    assert entities["/agents/3/x_hat"].t_min < KILL_AT_S < entities["/agents/3/x_hat"].t_max
    assert entities["/world/target/circle"].static
    assert entities["/cloud/ring/version"].rows >= 3  # the start, then a step: 3 off the ring
    assert entities["/cloud/ring/changes"].rows >= 2
    assert entities["/launcher/supervision"].rows == 2  # the death and the restart
    assert KILL_AT_S <= entities["/launcher/supervision"].t_min < END_S


def test_view_print_lists_the_recording(flown, capsys):
    run_dir, _ = flown
    assert cli.main(["view", str(run_dir), "--print"]) == 0
    listed = {line.split()[0] for line in capsys.readouterr().out.splitlines()[2:]}
    wanted = {"/agents/1/x_hat", "/agents/2/circle", "/vehicles/3/armed", "/tau_next/1"}
    assert (
        wanted | {"/world/target/circle", "/cloud/ring/version", "/launcher/supervision"} <= listed
    )

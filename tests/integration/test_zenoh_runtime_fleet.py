"""``zenoh.runtime = "pools"`` reaches every process of a fleet ``circumnav up`` starts (the
router and the cloud by ``--zenoh-runtime``, the others through the config): each keeps Zenoh's
own thread pools. The default ("single") is checked on the mission fleet
(test_fleet_mission.py)."""

from __future__ import annotations

import time

import pytest

from deploy.launch.up import Fleet
from tests.integration.conftest import fleet_config, thread_names

pytestmark = [pytest.mark.integration, pytest.mark.small_fleet]


def test_pools_reach_every_process_of_the_fleet(run_dir):
    cfg = fleet_config(2, zenoh__runtime="pools")
    with Fleet(cfg, run_dir, recording=False) as fleet:
        pids = {name: c.pid for name, c in fleet.sup.children.items()}
        assert {"router", "cloud", "world", "agent-1", "agent-2"} <= set(pids)
        deadline = time.monotonic() + 20.0  # Zenoh starts its runtimes' threads as needed
        while True:
            fleet.pump(0.5)
            names = {name: set(thread_names(pid)) for name, pid in pids.items()}
            # an accepted link (acc) or its own rx/tx threads: a runtime not handed over
            pooled = {n for n, t in names.items() if t & {"acc-0", "rx-0", "tx-0"}}
            if pooled == set(pids) or time.monotonic() > deadline:
                break
        fleet.stop()
    assert pooled == set(pids), {n: sorted(t) for n, t in names.items() if n not in pooled}

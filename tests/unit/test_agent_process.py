"""The agent process's choices from the config (no Zenoh)."""

import pytest

from agent.process import command_lead
from deploy.config import load_config


@pytest.mark.parametrize(
    ("overrides", "lead"),
    [
        ({}, 0.15),  # the default second-order vehicle's velocity lag tau_v
        ({"vehicles.model": "single_integrator"}, 0.0),
        ({"links.mavlink.delay_s": "0.1"}, 0.25),  # radio delay: the fault suite's 100 ms
        ({"links.command.delay_s": "0.02", "links.mavlink.delay_s": "0.03"}, 0.2),
        ({"links.cloud.delay_s": "0.05", "links.mocap.delay_s": "0.01"}, 0.15),  # not on the path
    ],
)
def test_command_lead_covers_the_lag_and_the_delays_a_command_crosses(overrides, lead):
    assert command_lead(load_config(None, overrides)) == pytest.approx(lead, abs=1e-12)

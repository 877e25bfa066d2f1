"""radio.startup.keepalive_action: the pure keep-alive policy of a setpoint stream."""

from __future__ import annotations

import math

import pytest

from radio.startup import KeepAlive, keepalive_action


@pytest.mark.parametrize(
    ("now", "last_sent", "stopped", "integrating", "expect"),
    [
        (0.04, 0.0, False, False, KeepAlive.WAIT),  # not due yet
        (0.05, 0.0, False, False, KeepAlive.RESEND),  # due: the last setpoint again
        (0.05, 0.0, False, True, KeepAlive.ADVANCE),  # due, integrating: the goal moves on
        (9.00, 0.0, True, False, KeepAlive.WAIT),  # stopped: the vehicle's failsafe acts
        (9.00, 0.0, True, True, KeepAlive.WAIT),
        (9.00, None, False, False, KeepAlive.WAIT),  # nothing sent yet
        (0.00, -math.inf, False, False, KeepAlive.RESEND),  # never sent at a known time
    ],
)
def test_keepalive_action(
    now: float, last_sent: float | None, stopped: bool, integrating: bool, expect: KeepAlive
) -> None:
    got = keepalive_action(now, last_sent, 0.05, stopped=stopped, integrating=integrating)
    assert got is expect

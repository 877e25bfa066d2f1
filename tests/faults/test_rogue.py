"""The rogue-client scenario (deploy/faults/rogue.py) on a real, secured fleet: an outsider
locked out, agent 2's credentials forging rows, poses and commands, every forgery refused and
counted or denied by the ACL, and the formation and the separation kept.  Flown without the
processes baseline (its comparison is the suite's); the checks do not need it."""

from __future__ import annotations

from pathlib import Path

import pytest

from deploy.faults import rogue, settings, suite


def test_the_rogue_scenario_is_registered_against_the_process_baseline() -> None:
    assert suite.SCENARIOS["rogue_client"] == (rogue.rogue_client, "processes")
    kinds = rogue.forgeries(10.0)
    names = [f.name for f in kinds]
    assert len(names) == len(set(names))
    assert {f.expect for f in kinds} >= {"acl", "future_tau", "omega_range", "too_fast"}


@pytest.mark.slow
@pytest.mark.fleet
@pytest.mark.integration
def test_rogue_client(tmp_path: Path) -> None:
    row = rogue.rogue_client(settings.SEED, tmp_path, None)  # type: ignore[arg-type]
    failed = "\n".join(f"{c.name}: {c.detail}" for c in row.failed())
    assert row.outcome == "pass", failed
    names = {c.name for c in row.checks}
    assert names >= {
        "formation",
        "separation",
        "outsider_locked_out",
        "acl_denied",
        "cloud_refused",
        "radio_refused",
        "data",
        "processes",
    }

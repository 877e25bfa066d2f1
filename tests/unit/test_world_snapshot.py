"""world.parts: the snapshot a restarted world resumes its vehicles from (no processes)."""

from __future__ import annotations

from types import SimpleNamespace

from world.parts import Snapshot, read_snapshot, write_snapshot
from world.vehicle import VehicleState


def emulated(agent: int, position, velocity):
    return SimpleNamespace(
        agent=agent, vehicle=SimpleNamespace(state=VehicleState(position, velocity))
    )


def test_a_snapshot_reads_back_for_its_own_run_only(tmp_path):
    path = tmp_path / "world_state.json"
    ems = [
        emulated(1, (1.0, 2.0, 1.5), (0.1, 0.0, 0.0)),
        emulated(3, (-1.0, 0.5, 1.5), (0.0, -0.2, 0.0)),
    ]
    write_snapshot(path, 1234.5, 8.25, 812, ems)  # type: ignore[arg-type]
    snap = read_snapshot(path, 1234.5)
    assert snap == Snapshot(
        8.25,
        812,
        {
            1: VehicleState((1.0, 2.0, 1.5), (0.1, 0.0, 0.0)),
            3: VehicleState((-1.0, 0.5, 1.5), (0.0, -0.2, 0.0)),
        },
    )
    assert read_snapshot(path, 1234.6) is None  # another run's (another epoch): starts instead
    assert read_snapshot(tmp_path / "none.json", 1234.5) is None
    path.write_text("{not json")
    assert read_snapshot(path, 1234.5) is None


def test_a_resumed_world_numbers_its_frames_above_any_its_predecessor_sent():
    snap = Snapshot(t=10.0, seq=1000, states={})
    # at 100 Hz the dead world may have sent up to frame 1000 + 100 (t - 10) + 1 by t
    for t_now in (10.0, 10.19, 12.5):
        assert snap.first_seq(t_now, 100.0) > 1000 + 100 * (t_now - 10.0) + 1
    assert snap.first_seq(9.0, 100.0) == 1002  # a clock behind the snapshot: still above it

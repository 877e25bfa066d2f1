"""deploy.launch.watch: the restart back-off and budget (pure), and the watch's decisions on
fake children (no processes)."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import pytest

from deploy.base.config import SupervisionSection
from deploy.launch.supervise import SupervisorError
from deploy.launch.watch import RestartBudget, Watch


def test_the_back_off_doubles_within_a_minute_up_to_its_ceiling():
    b = RestartBudget(backoff_s=0.5, backoff_max_s=3.0, max_per_min=10)
    assert [b.on_death(t) for t in (0.0, 1.0, 2.0, 3.0, 4.0, 5.0)] == [0.5, 1.0, 2.0, 3.0, 3.0, 3.0]


def test_restarts_older_than_a_minute_no_longer_count():
    b = RestartBudget(backoff_s=0.5, backoff_max_s=8.0, max_per_min=2)
    assert b.on_death(0.0) == 0.5 and b.on_death(10.0) == 1.0
    assert b.on_death(59.9) is None  # the third death within 60 s: over the budget
    assert b.on_death(60.0) == 1.0  # the one at t = 0 left the window; the one at 10 s not
    assert b.on_death(69.9) is None  # still two within the window: 10 and 60
    assert b.on_death(200.0) == 0.5  # a quiet minute: the back-off starts over


def test_the_budget_follows_the_config_section():
    b = RestartBudget.of(
        SupervisionSection(backoff_s=1.0, backoff_max_s=2.0, max_restarts_per_min=1)
    )
    assert (b.on_death(5.0), b.on_death(6.0)) == (1.0, None)


@dataclass(eq=False)
class FakeChild:
    name: str
    pid: int = 100
    returncode: int | None = None
    deliberate: bool = False
    notes: list[str] = field(default_factory=list)
    restarts: int = 0
    fail_restart: bool = False

    def note(self, text: str) -> None:
        self.notes.append(text)

    def restart(self) -> None:
        if self.fail_restart:
            raise SupervisorError(f"{self.name}: cannot start")
        self.restarts += 1
        self.pid += 1
        self.returncode, self.deliberate = None, False


class Clock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


@pytest.fixture
def now(monkeypatch):
    clock = Clock()
    monkeypatch.setattr("deploy.launch.watch.time.monotonic", clock)
    return clock


def make(tmp_path: Path, names, ready=None, **policy):
    children = {n: FakeChild(n) for n in names}
    ready_set = ready if ready is not None else set()
    w = Watch(
        SupervisionSection(**policy),
        children,  # type: ignore[arg-type]
        lambda name, child: lambda: name in ready_set,
        lambda: 12.5,
        tmp_path / "launcher.log",
        ready_timeout_s=5.0,
    )
    lines: list[str] = []
    w.echo = lines.append
    return w, children, ready_set, lines


def test_a_dead_agent_is_restarted_after_its_back_off_and_probed_until_ready(tmp_path, now):
    w, kids, ready, lines = make(tmp_path, ["cloud", "agent-2"], backoff_s=0.5)
    w.poll()
    assert w.deaths == [] and w.summary() == ""
    kids["agent-2"].returncode = -9
    w.poll()
    assert w.deaths == [{"t": 12.5, "role": "agent-2", "code": -9}]
    assert "agent-2 (pid 100) died with exit code -9; restart 1 in 0.50 s" in lines[-1]
    assert w.pending() == ["agent-2"] and "(down: agent-2)" in w.summary()
    now.t = 0.4
    w.poll()
    assert kids["agent-2"].restarts == 0  # not yet due: nothing blocks, nothing starts
    now.t = 0.5
    w.poll()
    assert kids["agent-2"].restarts == 1 and w.restarts == []
    now.t = 1.7
    ready.add("agent-2")
    w.poll()
    assert w.restarts == [{"t": 12.5, "role": "agent-2", "pid": 101, "ready_s": 1.2}]
    assert w.summary() == "  deaths 1 restarts 1" and w.failed is None
    log = (tmp_path / "launcher.log").read_text()
    assert "died with exit code -9" in log and "agent-2 restarted (pid 101)" in log
    assert any("died" in n for n in kids["agent-2"].notes)
    assert w.as_dict()["deaths"] == w.deaths and w.as_dict()["failed"] is None


def test_what_the_supervisor_stopped_or_killed_is_no_death(tmp_path, now):
    w, kids, _, _ = make(tmp_path, ["cloud"])
    kids["cloud"].returncode, kids["cloud"].deliberate = -9, True
    w.poll()
    assert w.deaths == [] and w.failed is None


def test_over_the_budget_the_run_ends_naming_the_role(tmp_path, now):
    w, kids, _, lines = make(tmp_path, ["world"], max_restarts_per_min=1, backoff_s=0.1)
    kids["world"].returncode = 1
    w.poll()
    now.t = 0.2
    w.poll()  # restarted
    kids["world"].returncode = 1  # dies again before it is ready
    w.poll()
    assert w.failed is not None and w.failed.startswith("world (pid 101) died with exit code 1")
    assert "more than 1 times within 60 s" in w.failed and "ending the run" in lines[-1]
    assert len(w.deaths) == 2 and w.restarts == []


def test_a_restart_not_ready_in_time_ends_the_run(tmp_path, now):
    w, kids, _, _ = make(tmp_path, ["radio-radio0"], backoff_s=0.1)
    kids["radio-radio0"].returncode = 3
    w.poll()
    now.t = 0.1
    w.poll()
    now.t = 5.2
    w.poll()
    assert w.failed == "radio-radio0 was restarted but not ready again within 5 s"


def test_a_restart_that_cannot_start_ends_the_run(tmp_path, now):
    w, kids, _, _ = make(tmp_path, ["router"], backoff_s=0.1)
    kids["router"].returncode, kids["router"].fail_restart = -9, True
    w.poll()
    now.t = 1.0
    w.poll()
    assert w.failed is not None and "router could not be restarted" in w.failed


def test_without_restarts_an_agent_is_left_out_and_anything_else_ends_the_run(tmp_path, now):
    w, kids, _, lines = make(tmp_path, ["cloud", "agent-1", "agent-3"], restart=False)
    kids["agent-3"].returncode = -9
    w.poll()
    w.poll()
    assert w.left_out == {"agent-3"} and len(w.deaths) == 1 and w.failed is None
    assert "not restarted (supervision.restart = false)" in lines[-1]
    assert kids["agent-3"].restarts == 0 and "(down: agent-3)" in w.summary()
    kids["cloud"].returncode = -9
    w.poll()
    assert w.failed is not None and w.failed.startswith("cloud (pid 100) died")
    assert "supervision.restart = false" in w.failed


def test_nothing_is_watched_while_the_fleet_stops(tmp_path, now):
    w, kids, _, _ = make(tmp_path, ["cloud", "agent-1"])
    kids["agent-1"].returncode = -9
    w.poll()
    assert w.pending() == ["agent-1"]
    w.stopping = True
    kids["cloud"].returncode = 0
    w.poll()
    assert len(w.deaths) == 1 and w.failed is None

"""deploy.faults.pauses: real processes are stopped in spells and always let go."""

import os
import signal
import subprocess
import sys
import time

import psutil
import pytest

from deploy.faults.pauses import ENV, PauseModel, Pauses, from_env

SLEEPER = "import time\nwhile True:\n    time.sleep(0.001)\n"


@pytest.fixture
def groups():
    procs = [
        subprocess.Popen([sys.executable, "-c", SLEEPER], start_new_session=True) for _ in range(2)
    ]
    try:
        yield procs
    finally:
        for p in procs:
            try:
                os.killpg(p.pid, signal.SIGCONT)
                os.killpg(p.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            p.wait(timeout=10)


def statuses(procs):
    return [psutil.Process(p.pid).status() for p in procs]


def wait_for(pred, timeout=5.0):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(0.005)
    return False


def test_every_group_is_stopped_in_a_spell_and_running_after(groups):
    model = PauseModel(1.0, 0.3, 0.3)  # every group, 0.3 s on, 0.3 s off
    with Pauses(model, lambda: [p.pid for p in groups]) as pz:
        assert wait_for(lambda: statuses(groups) == [psutil.STATUS_STOPPED] * 2)
        assert wait_for(lambda: psutil.STATUS_STOPPED not in statuses(groups))
    assert pz.spells >= 1 and pz.paused_s >= 2 * 0.3 * pz.spells - 1e-9
    assert psutil.STATUS_STOPPED not in statuses(groups)


def test_groups_are_let_go_when_the_run_fails_mid_spell(groups):
    model = PauseModel(1.0, 0.9, 0.9)
    with pytest.raises(RuntimeError), Pauses(model, lambda: [p.pid for p in groups]):
        assert wait_for(lambda: statuses(groups) == [psutil.STATUS_STOPPED] * 2)
        raise RuntimeError("the scenario failed")
    assert wait_for(lambda: psutil.STATUS_STOPPED not in statuses(groups), timeout=0.5)


def test_a_group_gone_meanwhile_is_skipped(groups):
    gone = subprocess.Popen([sys.executable, "-c", "pass"], start_new_session=True)
    gone.wait(timeout=10)
    pids = [gone.pid, groups[0].pid]
    with Pauses(PauseModel(1.0, 0.05, 0.05), lambda: pids) as pz:
        assert wait_for(lambda: pz.spells >= 2)
    assert psutil.Process(groups[0].pid).status() != psutil.STATUS_STOPPED


@pytest.mark.parametrize(
    ("text", "named"),
    [
        ("0.3,0.01", "SHARE,MIN_S,MAX_S"),
        ("0,0.01,0.1", "share = 0.0"),
        ("0.3,0.2,0.1", "min_s = 0.2, max_s = 0.1"),
        ("0.3,0.01,5", "max_s = 5.0"),
    ],
)
def test_bad_pauses_name_the_value_and_what_was_expected(text, named):
    with pytest.raises(ValueError, match="expected") as exc:
        PauseModel.parse(text)
    assert named in str(exc.value)


def test_the_environment_variable_is_read_and_named_in_its_error(monkeypatch):
    monkeypatch.delenv(ENV, raising=False)
    assert from_env() is None
    monkeypatch.setenv(ENV, "0.3,0.01,0.08")
    assert from_env() == PauseModel(0.3, 0.01, 0.08)
    monkeypatch.setenv(ENV, "lots")
    with pytest.raises(ValueError, match=ENV):
        from_env()

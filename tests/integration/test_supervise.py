"""Integration tests of deploy.launch.supervise with tiny real child processes.

The children are modes of a helper module written to the test's tmp dir and run as
``python -m sv_child <mode> ...``, exactly as the launcher runs our services. "Gone" means no
such process or a zombie: orphaned grandchildren are reparented to PID 1, which in some
containers never reaps them (``os.kill(pid, 0)`` still succeeds on a zombie).
"""

from __future__ import annotations

import json
import os
import signal
import time
from collections.abc import Iterator
from pathlib import Path

import psutil
import pytest

import deploy
from deploy.launch.supervise import (
    Child,
    ChildNotReady,
    StopTimeouts,
    Supervisor,
    SupervisorError,
    ready_file,
)

pytestmark = pytest.mark.integration

CHILD = """
import os, signal, subprocess, sys, time
from pathlib import Path

from deploy.base.orphan import die_with_launcher
from deploy.base.session import write_ready
from deploy.launch.supervise import StopTimeouts, Supervisor, ready_file


def write_ready_file(path):
    write_ready(Path(path), {})


def idle():
    while True:
        time.sleep(0.02)


def main():
    die_with_launcher()  # as every role's entry point does
    mode, *args = sys.argv[1:]
    print(f"child {mode} pid {os.getpid()}", flush=True)
    if mode == "ready":  # start-up work, then ready; exits 0 on SIGINT
        time.sleep(0.1)
        write_ready_file(args[0])
        try:
            idle()
        except KeyboardInterrupt:
            print("clean shutdown", flush=True)
    elif mode == "die":  # fails before it is ready
        print("fatal: fleet.kappa = -1.0: expected a number > 0", file=sys.stderr, flush=True)
        sys.exit(3)
    elif mode == "stubborn":  # ignores SIGINT and SIGTERM
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        write_ready_file(args[0])
        idle()
    elif mode == "spawner":  # leaves a grandchild that ignores SIGINT in its process group
        code = "import signal, time\\nsignal.signal(signal.SIGINT, signal.SIG_IGN)\\n" \\
               "while True: time.sleep(0.02)"
        grandchild = subprocess.Popen([sys.executable, "-c", code])
        Path(args[1]).write_text(str(grandchild.pid))
        write_ready_file(args[0])
        try:
            idle()
        except KeyboardInterrupt:
            pass
    elif mode == "busy":  # 64 MiB touched and 0.3 s of CPU before ready
        blob = b"\\x01" * (64 << 20)
        t0 = time.process_time()
        while time.process_time() - t0 < 0.3:
            pass
        write_ready_file(args[0])
        idle()
        print(len(blob))
    elif mode == "supervisor":  # a supervisor of its own, to be sent SIGTERM or SIGKILL
        log_dir, ready, pid_file, *how = args  # how: [inner mode, "no-lifeline"]
        inner_mode = how[0] if how else "ready"
        lifeline = "no-lifeline" not in how
        with Supervisor(log_dir, StopTimeouts(2.0, 1.0, 1.0), lifeline=lifeline) as sup:
            extra = [pid_file + ".grandchild"] if inner_mode == "spawner" else []
            inner = sup.start("inner", ["sv_child", inner_mode, ready + ".inner", *extra])
            inner.wait_ready(ready_file(ready + ".inner", inner), 10.0)
            Path(pid_file).write_text(str(inner.pid))
            write_ready_file(ready)
            idle()


main()
"""

FAST = StopTimeouts(sigint_s=0.3, sigterm_s=0.3, sigkill_s=2.0)


def gone(pid: int) -> bool:
    try:
        return psutil.Process(pid).status() == psutil.STATUS_ZOMBIE
    except psutil.NoSuchProcess:
        return True


@pytest.fixture
def env(tmp_path: Path) -> dict[str, str]:
    (tmp_path / "sv_child.py").write_text(CHILD, encoding="utf-8")
    repo = Path(deploy.__file__).resolve().parents[1]
    return {"PYTHONPATH": os.pathsep.join([str(tmp_path), str(repo)])}


@pytest.fixture
def sup(tmp_path: Path, env: dict[str, str]) -> Iterator[Supervisor]:
    """A supervisor whose teardown is checked: no child process left behind."""
    with Supervisor(tmp_path / "logs", StopTimeouts(2.0, 1.0, 2.0)) as s:
        yield s
        pids = [c.pid for c in s.children.values()]
    assert all(gone(pid) for pid in pids)


def start(sup: Supervisor, env: dict[str, str], name: str, *args: str) -> Child:
    return sup.start(name, ["sv_child", *args], env=env)


def test_ready_file_probe_and_clean_stop(
    sup: Supervisor, env: dict[str, str], tmp_path: Path
) -> None:
    ready = tmp_path / "a.ready"
    child = start(sup, env, "a", "ready", str(ready))
    assert not ready_file(ready, child)()
    child.wait_ready(ready_file(ready, child), timeout=10.0)
    assert child.alive() and json.loads(ready.read_text())["pid"] == child.pid
    assert os.getpgid(child.pid) == child.pid  # its own process group (new session)
    assert sup.stop_all() == {"a": 0}
    assert gone(child.pid)
    log = (tmp_path / "logs" / "a.log").read_text()
    assert f"child ready pid {child.pid}" in log and "clean shutdown" in log


def test_child_that_dies_before_ready_reports_its_log(
    sup: Supervisor, env: dict[str, str], tmp_path: Path
) -> None:
    child = start(sup, env, "broken", "die")
    t0 = time.monotonic()
    with pytest.raises(ChildNotReady) as info:
        child.wait_ready(ready_file(tmp_path / "never"), timeout=10.0)
    assert time.monotonic() - t0 < 5.0  # noticed the death, not the deadline
    message = str(info.value)
    assert "broken exited with code 3 before it was ready" in message
    assert "fatal: fleet.kappa = -1.0: expected a number > 0" in message
    assert child.returncode == 3


def test_deadline_passes(sup: Supervisor, env: dict[str, str], tmp_path: Path) -> None:
    child = start(sup, env, "slow", "ready", str(tmp_path / "slow.ready"))
    t0 = time.monotonic()
    with pytest.raises(ChildNotReady, match=r"slow \(pid \d+\) not ready within 0.5 s"):
        child.wait_ready(lambda: False, timeout=0.5)
    assert 0.5 <= time.monotonic() - t0 < 3.0
    assert child.alive()  # the fixture's teardown stops it


def test_child_ignoring_sigint_is_killed_within_bound(tmp_path: Path, env: dict[str, str]) -> None:
    with Supervisor(tmp_path / "logs", FAST) as sup:
        child = start(sup, env, "stubborn", "stubborn", str(tmp_path / "s.ready"))
        child.wait_ready(ready_file(tmp_path / "s.ready", child), timeout=10.0)
        t0 = time.monotonic()
        codes = sup.stop_all()
        elapsed = time.monotonic() - t0
    assert codes == {"stubborn": -signal.SIGKILL}
    # SIGINT wait + SIGTERM wait, then SIGKILL acts at once; 1 s of slack for a loaded host.
    assert FAST.sigint_s + FAST.sigterm_s <= elapsed < FAST.sigint_s + FAST.sigterm_s + 1.0
    assert gone(child.pid)


def test_grandchildren_in_the_group_are_stopped_too(
    sup: Supervisor, env: dict[str, str], tmp_path: Path
) -> None:
    pid_file = tmp_path / "grandchild.pid"
    child = start(sup, env, "spawner", "spawner", str(tmp_path / "sp.ready"), str(pid_file))
    child.wait_ready(ready_file(tmp_path / "sp.ready", child), timeout=10.0)
    grandchild = int(pid_file.read_text())
    assert not gone(grandchild) and os.getpgid(grandchild) == child.pid
    # The leader exits on SIGINT; the grandchild ignores SIGINT and is ended by SIGTERM.
    assert sup.stop_all() == {"spawner": 0}
    assert gone(grandchild)


def test_stop_all_order(sup: Supervisor, env: dict[str, str], tmp_path: Path) -> None:
    children = [start(sup, env, n, "ready", str(tmp_path / f"{n}.ready")) for n in "abc"]
    for c in children:
        c.wait_ready(ready_file(tmp_path / f"{c.name}.ready", c), timeout=10.0)
    codes = sup.stop_all(order=["b"])
    assert list(codes) == ["b", "c", "a"] and set(codes.values()) == {0}
    with pytest.raises(SupervisorError, match="no children named"):
        sup.stop_all(order=["nope"])


def test_kill_and_restart(sup: Supervisor, env: dict[str, str], tmp_path: Path) -> None:
    ready = tmp_path / "r.ready"
    child = start(sup, env, "r", "ready", str(ready))
    child.wait_ready(ready_file(ready, child), timeout=10.0)
    old_pid = child.pid
    child.kill(signal.SIGKILL)
    assert child.wait(timeout=5.0) == -signal.SIGKILL
    child.restart()
    assert child.pid != old_pid and gone(old_pid)
    child.wait_ready(ready_file(ready, child), timeout=10.0)  # the stale file does not count
    assert child.alive()
    assert child.log_path.read_text().count("circumnav supervisor: starting") == 2
    with pytest.raises(SupervisorError, match="already running"):
        start(sup, env, "r", "ready", str(ready))


def test_resource_usage(sup: Supervisor, env: dict[str, str], tmp_path: Path) -> None:
    child = start(sup, env, "busy", "busy", str(tmp_path / "b.ready"))
    child.wait_ready(ready_file(tmp_path / "b.ready", child), timeout=10.0)
    usage = child.resource_usage()
    assert usage.rss_bytes >= 64 << 20
    assert usage.cpu_s >= 0.25
    sup.stop_all()
    with pytest.raises(SupervisorError, match="no resource usage"):
        child.resource_usage()


def test_sigterm_to_a_supervisor_stops_its_children(
    sup: Supervisor, env: dict[str, str], tmp_path: Path
) -> None:
    ready, pid_file = tmp_path / "outer.ready", tmp_path / "inner.pid"
    inner_logs = tmp_path / "inner-logs"
    outer = start(sup, env, "outer", "supervisor", str(inner_logs), str(ready), str(pid_file))
    outer.wait_ready(ready_file(ready, outer), timeout=10.0)
    inner = int(pid_file.read_text())
    assert not gone(inner) and os.getpgid(inner) != outer.pid
    outer.kill(signal.SIGTERM)
    assert outer.wait(timeout=10.0) == 128 + signal.SIGTERM
    assert gone(inner)
    assert "clean shutdown" in (inner_logs / "inner.log").read_text()


def test_exception_in_the_block_still_tears_down(tmp_path: Path, env: dict[str, str]) -> None:
    with pytest.raises(RuntimeError, match="boom"), Supervisor(tmp_path / "logs", FAST) as sup:
        child = start(sup, env, "a", "ready", str(tmp_path / "a.ready"))
        child.wait_ready(ready_file(tmp_path / "a.ready", child), timeout=10.0)
        raise RuntimeError("boom")
    assert gone(child.pid) and child.returncode == 0


def test_children_stop_cleanly_on_sigint_even_when_the_launcher_ignores_it(
    sup: Supervisor, env: dict[str, str], tmp_path: Path
) -> None:
    # a shell starts a background job (`circumnav up &` in a script) with SIGINT ignored, and
    # an ignored signal stays ignored across exec: the child would only stop on SIGTERM
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        ready = tmp_path / "a.ready"
        child = start(sup, env, "a", "ready", str(ready))
    finally:
        signal.signal(signal.SIGINT, previous)
    child.wait_ready(ready_file(ready, child), timeout=10.0)
    assert sup.stop_all() == {"a": 0}
    assert "clean shutdown" in (tmp_path / "logs" / "a.log").read_text()


@pytest.mark.parametrize("lifeline", [True, False])
def test_a_sigkilled_supervisors_children_die_with_it(
    sup: Supervisor, env: dict[str, str], tmp_path: Path, lifeline: bool
) -> None:
    """PR_SET_PDEATHSIG (asked for by the child, deploy.base.orphan) kills the child; with the
    lifeline's reaper its own children (its process group) go too."""
    ready, pid_file = tmp_path / "outer.ready", tmp_path / "inner.pid"
    how = ["spawner"] if lifeline else ["ready", "no-lifeline"]
    outer = start(
        sup, env, "outer", "supervisor", str(tmp_path / "in"), str(ready), str(pid_file), *how
    )
    outer.wait_ready(ready_file(ready, outer), timeout=10.0)
    inner = int(pid_file.read_text())
    family = [inner]
    if lifeline:
        family.append(int((tmp_path / "inner.pid.grandchild").read_text()))
    assert not any(gone(p) for p in family) and os.getpgid(inner) != outer.pid
    os.kill(outer.pid, signal.SIGKILL)
    deadline = time.monotonic() + 5.0
    while not all(gone(p) for p in family) and time.monotonic() < deadline:
        time.sleep(0.02)
    assert all(gone(p) for p in family), [p for p in family if not gone(p)]

"""Supervision in the launcher with real fleets on loopback: a killed agent is restarted and
reported; ``circumnav up`` stops on SIGHUP with its run folder complete, leaves nothing behind
when SIGKILLed, ends non-zero naming a role it could not keep, and refuses a busy port."""

from __future__ import annotations

import contextlib
import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import psutil
import pytest

from deploy.base.config import DeployConfig, load_config
from deploy.base.ports import config_bindings, in_use, loopback_overrides

pytestmark = [pytest.mark.integration, pytest.mark.small_fleet]
SMALL = {
    "fleet.kappa": "1.0",
    "fleet.alpha": "0.5",
    "vehicles.model": '"single_integrator"',
    # the paper's ring of all N: what comes back is the supervisor's doing alone
    "membership.enabled": "false",
}


def gone(pid: int) -> bool:
    try:
        return psutil.Process(pid).status() == psutil.STATUS_ZOMBIE
    except psutil.NoSuchProcess:
        return True


def wait_for(cond, timeout: float, poll: float = 0.05) -> bool:
    deadline = time.monotonic() + timeout
    while not cond():
        if time.monotonic() >= deadline:
            return False
        time.sleep(poll)
    return True


class Up:
    """``circumnav up`` as a child process, its stdout collected line by line; teardown
    kills whatever of it is left (processes whose command line names its run folder)."""

    def __init__(self, out: Path, overrides: dict[str, str], duration: float) -> None:
        self.out = out
        self.cfg: DeployConfig = load_config(None, overrides)
        sets = [a for k, v in overrides.items() for a in ("--set", f"{k}={v}")]
        cmd = [sys.executable, "-m", "deploy.cli", "up", *sets, "--duration", str(duration)]
        cmd += ["--no-recording", "--out", str(out)]
        self.proc = subprocess.Popen(
            cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True
        )
        self.lines: list[str] = []
        self.reader = threading.Thread(target=self._read, daemon=True)
        self.reader.start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self.lines.append(line)

    def wait_line(self, text: str, timeout: float) -> bool:
        return wait_for(lambda: any(text in line for line in self.lines), timeout)

    def run_dir(self) -> Path:
        (folder,) = self.out.iterdir()
        return folder

    def fleet_pids(self) -> list[int]:
        """The launcher's descendants: its roles and the lifeline's reaper."""
        return [p.pid for p in psutil.Process(self.proc.pid).children(recursive=True)]

    def leftovers(self) -> list[int]:
        out = []
        for p in psutil.process_iter(["cmdline", "status"]):
            cmd = " ".join(p.info["cmdline"] or [])
            if str(self.out) in cmd and p.info["status"] != psutil.STATUS_ZOMBIE:
                out.append(p.pid)
        return out

    def close(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
        self.proc.wait()
        for pid in self.leftovers():
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGKILL)


@pytest.fixture
def up(tmp_path: Path) -> Iterator[list[Up]]:
    made: list[Up] = []
    yield made
    for u in made:
        u.close()


def start_up(made: list[Up], out: Path, duration: float, **extra: str) -> Up:
    u = Up(out, {**loopback_overrides(2), **SMALL, **extra}, duration)
    made.append(u)
    return u


def test_a_busy_port_is_found_before_anything_starts(tmp_path: Path, up: list[Up]) -> None:
    with socket.create_server(("127.0.0.1", 0)) as held:
        port = held.getsockname()[1]
        u = start_up(up, tmp_path / "out", 5, **{"zenoh.router": f'"tcp/127.0.0.1:{port}"'})
        assert u.proc.wait(60) == 2
    err = u.proc.stderr.read() if u.proc.stderr else ""
    assert err == (
        f'error: zenoh.router = "tcp/127.0.0.1:{port}": TCP port {port} is in use '
        "(expected a free port)\n"
    )
    assert not (tmp_path / "out").exists() or not any((tmp_path / "out").iterdir())


def test_sigkill_of_up_leaves_no_process_of_the_fleet(tmp_path: Path, up: list[Up]) -> None:
    u = start_up(up, tmp_path / "out", 60)
    assert u.wait_line("all processes ready", 60), "".join(u.lines)
    pids = u.fleet_pids()
    # router, cloud, world, radio, 2 agents and the lifeline's reaper; no role starts
    # processes of its own (the reaper would kill their process group if one did)
    assert len(pids) == 7, [psutil.Process(p).cmdline() for p in pids]
    assert all(psutil.Process(p).children() == [] for p in pids)
    u.proc.kill()
    t0 = time.monotonic()
    assert wait_for(lambda: all(gone(p) for p in pids), 5.0), [p for p in pids if not gone(p)]
    assert time.monotonic() - t0 < 5.0
    busy = [b for b in config_bindings(u.cfg) if in_use(b.proto, b.host, b.port)]
    assert busy == []


def test_a_killed_agent_is_restarted_and_sighup_stops_the_fleet_with_its_folder_complete(
    tmp_path: Path, up: list[Up]
) -> None:
    u = start_up(up, tmp_path / "out", 60)
    assert u.wait_line("t = ", 60), "".join(u.lines)
    run = u.run_dir()
    old = json.loads((run / "ready" / "agent-2.json").read_text())["pid"]
    os.kill(old, signal.SIGKILL)  # from outside, as a crash: not the supervisor's doing
    assert u.wait_line("agent-2 restarted", 30), "".join(u.lines)
    assert u.wait_line("deaths 1 restarts 1", 5)  # the progress line
    pids = u.fleet_pids()
    u.proc.send_signal(signal.SIGHUP)
    assert u.proc.wait(30) == 0, u.proc.stderr.read() if u.proc.stderr else ""
    assert wait_for(lambda: all(gone(p) for p in pids), 5.0)
    for name in ("metrics.json", "poses.csv", "accesses.csv", "summary.png"):
        assert (run / name).stat().st_size > 0, name
    assert any("SIGHUP: stopping the fleet" in line for line in u.lines)
    m = json.loads((run / "metrics.json").read_text())
    assert set(m["exit_codes"].values()) == {0}, m["exit_codes"]
    sup = m["supervision"]
    assert [(d["role"], d["code"]) for d in sup["deaths"]] == [("agent-2", -signal.SIGKILL)]
    assert [r["role"] for r in sup["restarts"]] == ["agent-2"] and sup["restarts"][0]["pid"] != old
    assert sup["failed"] is None
    log = (run / "logs" / "agent-2.log").read_text()
    assert "died with exit code -9; restart 1 in 0.50 s" in log and "agent-2 restarted" in log
    assert log.count("agent ready:") == 2  # the role's ready line, once per start
    assert "agent-2 restarted" in (run / "logs" / "launcher.log").read_text()


def test_without_restarts_a_dead_cloud_ends_up_non_zero_naming_it(
    tmp_path: Path, up: list[Up]
) -> None:
    u = start_up(up, tmp_path / "out", 60, **{"supervision.restart": "false"})
    assert u.wait_line("t = ", 60), "".join(u.lines)
    cloud = json.loads((u.run_dir() / "ready" / "cloud.json").read_text())["pid"]
    os.kill(cloud, signal.SIGKILL)
    assert u.proc.wait(30) == 1
    err = u.proc.stderr.read() if u.proc.stderr else ""
    assert f"error: cloud (pid {cloud}) died with exit code -9; supervision.restart = false" in err
    m = json.loads((u.run_dir() / "metrics.json").read_text())["supervision"]
    assert [(d["role"], d["code"]) for d in m["deaths"]] == [("cloud", -9)]
    assert m["failed"].startswith("cloud") and m["restarts"] == []

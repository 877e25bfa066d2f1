"""Scenarios of bad configuration and a vehicle that never answers."""

from __future__ import annotations

import contextlib
import re
import shutil
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Sequence
from pathlib import Path

from deploy.base.ports import fleet_ports, free_port
from deploy.faults.results import Check, FaultResult
from deploy.faults.runner import RunRecord


def run_up(args: Sequence[str], out: Path, timeout: float) -> tuple[int | None, str, list[int]]:
    """``circumnav up ARGS --out OUT`` as a child (SIGINT, then SIGKILL on a timeout): exit
    status, stderr and the PIDs of its processes still running (killed, not leaked)."""
    import psutil

    out.mkdir(parents=True, exist_ok=True)
    cmd = [sys.executable, "-m", "deploy.cli", "up", *args, "--out", str(out)]
    proc = subprocess.Popen(
        cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True
    )
    try:
        _, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.send_signal(signal.SIGINT)
        try:
            _, err = proc.communicate(timeout=30)
        except subprocess.TimeoutExpired:
            proc.kill()
            _, err = proc.communicate()
        err = f"(timed out after {timeout:.0f} s) " + err
    left = []
    for p in psutil.process_iter(["cmdline", "status"]):  # ours name our run folder
        with contextlib.suppress(psutil.Error):
            if p.info["status"] != psutil.STATUS_ZOMBIE and any(
                str(out) in part for part in (p.info["cmdline"] or [])
            ):
                left.append(p.pid)
                p.kill()
    return proc.returncode, err, left


QUICK_UP = ("--duration", "1", "--quiet", "--no-recording")
BAD_CONFIGS: tuple[tuple[str, str, str], ...] = (
    # (case, TOML text or "--set K=V" overrides, the key the message must name)
    ("unknown key", "[fleet]\nkapa = 1.0\n", "fleet.kapa"),
    ("negative gain", "--set fleet.kappa=-1.0", "fleet.kappa"),
    ("zero gain", "--set fleet.alpha=0", "fleet.alpha"),
    ("N < 2", "--set fleet.n=1", "fleet.n"),
    ("D* <= 0", "--set fleet.d_star=0.0", "fleet.d_star"),
    (
        "duplicate ports",
        "--set zenoh.router=tcp/127.0.0.1:{p} --set vehicles.base_port={p}",
        "vehicles.base_port",
    ),
)


def _case_check(case: str, key: str, rc: int | None, err: str, left: list[int], out: Path) -> Check:
    named = re.search(rf"{re.escape(key)} = .+: expected .+", err) is not None
    started = [p.name for p in out.iterdir()] if out.exists() else []
    ok = rc == 2 and named and not left and not started
    line = err.strip().splitlines()[-1] if err.strip() else "(no message)"
    return Check(
        case,
        ok,
        f"exit {rc}; {line[:160]!r}; run folders {started or 'none'}; "
        f"processes left {left or 'none'}",
    )


def bad_config(seed: int, out: Path, base: RunRecord | None = None) -> FaultResult:
    """``circumnav up`` with each bad configuration: exit 2, a message naming the key and the
    expected value, nothing started."""
    start = time.monotonic()
    root = out / "bad_config"
    shutil.rmtree(root, ignore_errors=True)
    checks = []
    for k, (case, spec, key) in enumerate(BAD_CONFIGS):
        case_out = root / f"case{k}"
        case_out.mkdir(parents=True)
        if spec.startswith("--set"):
            args = spec.format(p=free_port()).split()
        else:
            path = case_out.parent / f"case{k}.toml"
            path.write_text(spec)
            args = [str(path)]
        rc, err, left = run_up([*args, *QUICK_UP], case_out, timeout=60)
        checks.append(_case_check(case, key, rc, err, left, case_out))
    params = "unknown key, kappa<0, alpha=0, n=1, D*=0, duplicate port"
    notes = f"{sum(c.ok for c in checks)}/{len(checks)} cases: exit 2, key named, nothing started"
    return FaultResult.plain(
        "bad_config", params, notes, start, checks=tuple(checks), run_dir=str(root)
    )


def missing_vehicle(seed: int, out: Path, base: RunRecord | None = None) -> FaultResult:
    """``circumnav up`` with a real vehicle whose URI answers nothing (a bound, silent UDP
    port): the radio must fail clearly, and ``up`` must exit 2 naming the key."""
    start = time.monotonic()
    root = out / "missing_vehicle"
    shutil.rmtree(root, ignore_errors=True)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as silent:
        silent.bind(("127.0.0.1", 0))  # nothing is ever answered from here
        uri = f"udpout:127.0.0.1:{silent.getsockname()[1]}"
        sets = ["fleet.n=2", f"fleet.name=miss{free_port()}"]
        sets += [f"{k}={v}" for k, v in fleet_ports(2).overrides().items()]
        sets.append(f'vehicles.real=[{{agent = 1, uri = "{uri}"}}]')
        args = [arg for kv in sets for arg in ("--set", kv)]
        rc, err, left = run_up([*args, *QUICK_UP], root, timeout=90)
    logs = list(root.glob("*/logs/radio-*.log"))
    radio_log = logs[0].read_text(errors="replace") if logs else ""
    failed = re.search(r"agent 1: offboard start-up failed: .*", radio_log)
    key = "vehicles.real[0].uri"
    named = re.search(rf"{re.escape(key)} = .+: expected .+", err) is not None
    checks = [
        Check(
            "radio_reports",
            failed is not None,
            f"radio log: {failed.group(0)[:120] if failed else 'no start-up failure logged'}",
        ),
        Check("up_exit_2", rc == 2, f"circumnav up exited {rc}"),
        Check("key_named", named, f"a line '{key} = ...: expected ...' on stderr: {named}"),
        Check("nothing_left", not left, f"processes left {left or 'none'}"),
    ]
    params = f"vehicles.real[0].uri = {uri} (silent)"
    notes = "radio logs the failure" if failed else "radio silent"
    return FaultResult.plain(
        "missing_vehicle", params, notes, start, checks=tuple(checks), run_dir=str(root)
    )

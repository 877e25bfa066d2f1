"""The lifeline: no process of a fleet outlives its launcher, even a SIGKILLed one.

Each child asks for ``PR_SET_PDEATHSIG`` = SIGKILL first thing after exec
(:func:`deploy.base.orphan.die_with_launcher`).  And a reaper, ``python -m
deploy.launch.lifeline`` in a session of its own, reads ``+PGID`` / ``-PGID`` lines (a child's
process group started / gone) on a pipe from the launcher; when the pipe closes (the launcher
died, however) it SIGKILLs every group still listed, so a child's own children go too.  A group
is killed only if its leader is unchanged (its start time in ``/proc/PID/stat``) or gone: the
kernel gives no new process a PID that is still a live group's id.
"""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
from pathlib import Path
from typing import IO


def start_time(pid: int) -> str | None:
    """The start time of process ``pid`` (``/proc/PID/stat`` field 22), None if it is gone."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    return stat.rsplit(")", 1)[1].split()[19]


class Lifeline:
    """The launcher's end: starts the reaper, lists and unlists process groups."""

    def __init__(self, log_path: Path) -> None:
        with open(log_path, "ab") as log:
            self._proc = subprocess.Popen(
                [sys.executable, "-m", "deploy.launch.lifeline"],
                stdin=subprocess.PIPE,
                stdout=log,
                stderr=subprocess.STDOUT,
                start_new_session=True,
            )
        assert self._proc.stdin is not None
        self._pipe: IO[bytes] | None = self._proc.stdin

    def _send(self, line: str) -> None:
        if self._pipe is not None:
            with contextlib.suppress(OSError):  # the reaper gone: PDEATHSIG still guards
                self._pipe.write(line.encode() + b"\n")
                self._pipe.flush()

    def hold(self, pgid: int) -> None:
        self._send(f"+{pgid}")

    def release(self, pgid: int) -> None:
        self._send(f"-{pgid}")

    def close(self, timeout: float = 2.0) -> None:
        """Close the pipe (the reaper kills what is still listed) and wait for it."""
        if self._pipe is None:
            return
        with contextlib.suppress(OSError):
            self._pipe.close()
        self._pipe = None
        try:
            self._proc.wait(timeout)
        except subprocess.TimeoutExpired:
            self._proc.kill()
            self._proc.wait()


def reap(lines: IO[str]) -> list[int]:
    """Read ``+PGID`` / ``-PGID`` lines until EOF, then SIGKILL the groups still listed (whose
    leader is unchanged or gone); returns the groups signalled."""
    held: dict[int, str | None] = {}
    for line in lines:
        with contextlib.suppress(ValueError):
            op, pgid = line[:1], int(line[1:])
            if op == "+":
                held[pgid] = start_time(pgid)
            elif op == "-":
                held.pop(pgid, None)
    killed = []
    for pgid, started in held.items():
        if (now := start_time(pgid)) is not None and now != started:
            continue  # the PID belongs to a new process: the old group is gone
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.killpg(pgid, signal.SIGKILL)
            killed.append(pgid)
    return killed


def main() -> int:
    for sig in (signal.SIGINT, signal.SIGHUP):
        signal.signal(sig, signal.SIG_IGN)
    if killed := reap(sys.stdin):
        print(f"lifeline: the launcher is gone; SIGKILL to process groups {killed}", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

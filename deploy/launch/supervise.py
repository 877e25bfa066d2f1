"""Process supervision shared by the launcher and the tests (STYLE.md practice 12).

Each child runs ``sys.executable -m <module> ...`` in a new session (a terminal's Ctrl-C reaches
only the supervisor, which stops the children in order), logging to ``<log_dir>/<name>.log``.
Stopping is SIGINT, SIGTERM, then SIGKILL to the process group, each with a bounded wait, until
the group is gone; zombies count as gone (a container's PID 1 may never reap an orphan).  No
child outlives the supervisor's process, even a SIGKILLed one (:mod:`deploy.launch.lifeline`).
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import FrameType
from typing import Any

import psutil

from deploy.base import orphan, zenoh_runtime
from deploy.launch.lifeline import Lifeline

POLL_S = 0.01  # polling period of readiness probes and stop waits [s]


STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)
"""What stops a supervisor: Ctrl-C, a ``kill``, a closed terminal."""


class SupervisorError(RuntimeError):
    """A child could not be started, made ready or stopped."""


@contextlib.contextmanager
def deferred_signals() -> Iterator[list[int]]:
    """The :data:`STOP_SIGNALS` append to the yielded list instead of acting (main thread
    only; elsewhere the list stays empty)."""
    got: list[int] = []
    if threading.current_thread() is not threading.main_thread():
        yield got
        return
    saved = {sig: signal.signal(sig, lambda s, _f: got.append(s)) for sig in STOP_SIGNALS}
    try:
        yield got
    finally:
        for sig, handler in saved.items():
            signal.signal(sig, handler)


@contextlib.contextmanager
def _sigint_reaches_children() -> Iterator[None]:
    """Start children with SIGINT at its default even if this process ignores it (a shell's
    background job): an ignored signal stays ignored across exec, a handled one is reset, so a
    no-op handler is installed around the fork (main thread only)."""
    ignored = (
        threading.current_thread() is threading.main_thread()
        and signal.getsignal(signal.SIGINT) == signal.SIG_IGN
    )
    if ignored:
        signal.signal(signal.SIGINT, lambda _s, _f: None)
    try:
        yield
    finally:
        if ignored:
            signal.signal(signal.SIGINT, signal.SIG_IGN)


class ChildNotReady(SupervisorError):
    """A child died, or its readiness probe did not pass before the deadline."""


@dataclass(frozen=True, slots=True)
class StopTimeouts:
    """Bounded waits [s] after SIGINT, after SIGTERM and after SIGKILL."""

    sigint_s: float = 5.0
    sigterm_s: float = 2.0
    sigkill_s: float = 2.0


@dataclass(frozen=True, slots=True)
class ResourceUsage:
    """CPU time (user + system) [s] and resident set size [bytes] of one child process."""

    cpu_s: float
    rss_bytes: int


def _group_alive(pgid: int) -> bool:
    """True if a non-zombie process is left in process group ``pgid``."""
    try:
        os.killpg(pgid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    for proc in psutil.process_iter(["status"]):
        try:
            if os.getpgid(proc.pid) == pgid and proc.info["status"] != psutil.STATUS_ZOMBIE:
                return True
        except (ProcessLookupError, psutil.Error):
            continue
    return False


@dataclass(eq=False)
class Child:
    """One supervised process (and its process group).  ``deliberate``: the supervisor itself
    signalled it since it was started (:meth:`kill`, :meth:`stop`), so an exit is no crash."""

    name: str
    argv: Sequence[str]
    _env: Mapping[str, str]
    log_path: Path
    _timeouts: StopTimeouts
    lifeline: Lifeline | None = None
    popen: subprocess.Popen[bytes] = field(init=False)
    deliberate: bool = field(default=False, init=False)

    def __post_init__(self) -> None:
        self.argv = tuple(self.argv)
        self._spawn()

    def _spawn(self) -> None:
        cmd = [sys.executable, "-m", *self.argv]
        with open(self.log_path, "ab") as log:
            log.write(f"--- circumnav supervisor: starting {' '.join(cmd)}\n".encode())
            log.flush()
            try:
                with _sigint_reaches_children():
                    self.popen = subprocess.Popen(
                        cmd,
                        stdin=subprocess.DEVNULL,
                        stdout=log,
                        stderr=subprocess.STDOUT,
                        env=self._env,
                        start_new_session=True,
                    )
            except OSError as exc:
                raise SupervisorError(f"{self.name}: cannot start {cmd}: {exc}") from exc
        self.deliberate = False
        if self.lifeline is not None:
            self.lifeline.hold(self.popen.pid)

    def note(self, text: str) -> None:
        """Append a supervisor's line to the child's log."""
        with contextlib.suppress(OSError), open(self.log_path, "ab") as log:
            log.write(f"\n--- circumnav supervisor: {text}\n".encode())

    @property
    def pid(self) -> int:
        """PID of the child, also its process-group and session id."""
        return self.popen.pid

    @property
    def returncode(self) -> int | None:
        """Exit code, ``-signal`` if killed by a signal, None while running."""
        return self.popen.poll()

    def alive(self) -> bool:
        return self.popen.poll() is None

    def wait(self, timeout: float) -> int | None:
        """Wait up to ``timeout`` [s] for the child to exit; its exit code or None."""
        try:
            return self.popen.wait(timeout)
        except subprocess.TimeoutExpired:
            return None

    def log_tail(self, max_lines: int = 20) -> str:
        try:
            data = self.log_path.read_bytes()[-16384:]
        except OSError:
            return ""
        return "\n".join(data.decode("utf-8", "replace").splitlines()[-max_lines:])

    def wait_ready(self, probe: Callable[[], bool], timeout: float, poll_s: float = POLL_S) -> None:
        """Poll ``probe`` until True; :class:`ChildNotReady` (with the log's tail) if the child
        exits first or ``timeout`` [s] passes."""
        deadline = time.monotonic() + timeout
        while not probe():
            if (rc := self.popen.poll()) is not None:
                why = f"{self.name} exited with code {rc} before it was ready"
            elif time.monotonic() >= deadline:
                why = f"{self.name} (pid {self.pid}) not ready within {timeout} s"
            else:
                time.sleep(poll_s)
                continue
            raise ChildNotReady(f"{why}; tail of {self.log_path}:\n{self.log_tail()}")

    def kill(self, sig: int = signal.SIGKILL) -> None:
        """Send ``sig`` to the child's process group unless it is gone (a reused PID is never
        signalled); does not wait.  The child's exit is then :attr:`deliberate`."""
        if self._gone():
            return
        self.deliberate = True
        with contextlib.suppress(ProcessLookupError):
            os.killpg(self.pid, sig)

    def stop(self) -> int | None:
        """SIGINT, SIGTERM, SIGKILL, each with a bounded wait, until the group is gone (a
        SIGSTOPped group is continued to handle them); the exit code (``-signal`` if killed)."""
        t = self._timeouts
        waits = (t.sigint_s, t.sigterm_s, t.sigkill_s)
        for sig, wait_s in zip((signal.SIGINT, signal.SIGTERM, signal.SIGKILL), waits, strict=True):
            if self._gone():
                break
            self.kill(sig)
            if sig != signal.SIGKILL:
                self.kill(signal.SIGCONT)
            deadline = time.monotonic() + wait_s
            while not self._gone() and time.monotonic() < deadline:
                time.sleep(POLL_S)
        if not self._gone():
            raise SupervisorError(f"{self.name} (pgid {self.pid}) survived SIGKILL")
        rc = self.popen.returncode
        self.deliberate = True
        if self.lifeline is not None:
            self.lifeline.release(self.pid)
        self.note(f"{self.name} exited with {rc}")
        return rc

    def _gone(self) -> bool:
        return self.popen.poll() is not None and not _group_alive(self.pid)

    def restart(self) -> None:
        """Stop the child and start the same command again (a new PID: probe readiness again)."""
        self.stop()
        self._spawn()

    def resource_usage(self) -> ResourceUsage:
        """CPU time and RSS of the child process (not its descendants)."""
        try:
            proc = psutil.Process(self.pid)
            with proc.oneshot():
                cpu = proc.cpu_times()
                return ResourceUsage(cpu.user + cpu.system, proc.memory_info().rss)
        except psutil.Error as exc:
            raise SupervisorError(f"{self.name}: no resource usage: {exc}") from exc


class Supervisor:
    """Owns children; ``with Supervisor(log_dir) as sup:`` stops them all on the way out.

    In the block SIGTERM and SIGHUP raise ``SystemExit(128 + signal)`` so teardown runs (main
    thread only); during the (bounded) teardown SIGINT, SIGTERM and SIGHUP are deferred.  With
    ``lifeline`` (the default) a reaper kills every child's process group if this process dies
    without a teardown (:mod:`deploy.launch.lifeline`).
    """

    def __init__(
        self,
        log_dir: str | os.PathLike[str],
        timeouts: StopTimeouts | None = None,
        lifeline: bool = True,
    ) -> None:
        self.log_dir = Path(log_dir)
        self.timeouts = timeouts or StopTimeouts()
        self.children: dict[str, Child] = {}
        self._stack = contextlib.ExitStack()
        self._previous: dict[int, Any] = {}  # SIGTERM and SIGHUP handlers before __enter__
        self._want_lifeline = lifeline
        self.lifeline: Lifeline | None = None

    def __enter__(self) -> Supervisor:
        if threading.current_thread() is threading.main_thread():
            for sig in STOP_SIGNALS[1:]:
                self._previous[sig] = signal.signal(sig, _raise_system_exit)
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def start(self, name: str, argv: Sequence[str], env: Mapping[str, str] | None = None) -> Child:
        """Run ``sys.executable -m argv[0] argv[1:]`` as child ``name``; ``env`` adds to this
        environment (with PYTHONUNBUFFERED=1, so the log is current)."""
        if name in self.children and self.children[name].alive():
            raise SupervisorError(f"a child named {name!r} is already running")
        if not argv:
            raise SupervisorError(f"{name}: argv must start with a module name")
        self.log_dir.mkdir(parents=True, exist_ok=True)
        if self._want_lifeline and self.lifeline is None:  # closed after every child stopped
            self.lifeline = Lifeline(self.log_dir / "lifeline.log")
            self._stack.callback(self.lifeline.close)
        # not this process's own ZENOH_RUNTIME: each child applies its zenoh.runtime
        inherited = zenoh_runtime.child_environ(os.environ)
        full_env = {**inherited, "PYTHONUNBUFFERED": "1", **(env or {})}
        full_env[orphan.LAUNCHER_PID_ENV] = str(os.getpid())  # the child dies with this process
        log = self.log_dir / f"{name}.log"
        child = Child(name, argv, full_env, log, self.timeouts, self.lifeline)
        self.children[name] = child
        self._stack.callback(_stop_if_running, child)
        return child

    def stop_all(self, order: Sequence[str] = ()) -> dict[str, int | None]:
        """Stop the children in ``order``, then the others, last started first; exit codes by
        name.  Every child is stopped even if one fails; the first failure is raised after."""
        if unknown := [n for n in order if n not in self.children]:
            raise SupervisorError(f"stop_all: no children named {unknown}")
        rest = [n for n in reversed(self.children) if n not in order]
        codes: dict[str, int | None] = {}
        error: SupervisorError | None = None
        for name in [*order, *rest]:
            try:
                codes[name] = self.children[name].stop()
            except SupervisorError as exc:
                error = error or exc
        if error is not None:
            raise error
        return codes

    def close(self) -> None:
        """Stop every child (last started first); a stop signal meanwhile is delivered after
        (SIGTERM or SIGHUP as ``SystemExit(128 + signal)`` if the supervisor handled it)."""
        handled = dict(self._previous)
        try:
            with deferred_signals() as deferred:
                self._stack.close()
        finally:
            for num, handler in self._previous.items():
                signal.signal(num, handler)
            self._previous.clear()
        for num in dict.fromkeys(deferred):
            if num in handled:
                raise SystemExit(128 + num)
            signal.raise_signal(num)


def _stop_if_running(child: Child) -> None:
    if not child._gone():
        child.stop()


def _raise_system_exit(signum: int, _frame: FrameType | None) -> None:
    raise SystemExit(128 + signum)


def ready_file(path: str | os.PathLike[str], child: Child | None = None) -> Callable[[], bool]:
    """Probe: the file exists and, with ``child``, its JSON ``pid`` is the child's current PID
    (so a stale file left by the run before a restart does not pass)."""
    p = Path(path)

    def probe() -> bool:
        try:
            text = p.read_text(encoding="utf-8")
            return child is None or int(json.loads(text).get("pid", -1)) == child.pid
        except (OSError, ValueError, AttributeError):
            return False

    return probe

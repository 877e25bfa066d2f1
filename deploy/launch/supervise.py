"""Process supervision shared by the launcher and the tests (STYLE.md practice 12).

A :class:`Supervisor` owns every child it starts through an ``ExitStack``; leaving its ``with``
block, for any reason, stops them all. Each child runs ``sys.executable -m <module> ...`` in a
new session (its own process group, so a terminal's Ctrl-C reaches only the supervisor, which
then stops the children in order), with stdout and stderr appended to ``<log_dir>/<name>.log``.
Readiness is a probe polled with a deadline, never a fixed sleep. Stopping a child sends SIGINT
to its process group, waits a bounded time, then SIGTERM, then SIGKILL, until the whole group
(grandchildren included) is gone.

Zombies count as gone: an orphaned grandchild is reparented to PID 1, which in some containers
never reaps it; it holds no resources but a process-table entry.
"""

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
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from types import FrameType, TracebackType
from typing import Any

import psutil

from deploy.base import zenoh_runtime

POLL_S = 0.01  # polling period of readiness probes and stop waits [s]


class SupervisorError(RuntimeError):
    """A child could not be started, made ready or stopped."""


@contextlib.contextmanager
def _sigint_reaches_children() -> Iterator[None]:
    """Start children with SIGINT at its default, even if this process ignores it.

    A shell starts a background job (``circumnav up &`` in a script) with SIGINT ignored, an
    ignored signal stays ignored across exec, and Python then installs no KeyboardInterrupt
    handler: the children would shrug off the SIGINT that asks them to stop cleanly, and be
    terminated after the grace period instead.  A handled signal is reset to its default at
    exec, so a no-op handler is installed around the fork (main thread only)."""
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


class Child:
    """One supervised process (and its process group)."""

    def __init__(
        self,
        name: str,
        argv: Sequence[str],
        env: Mapping[str, str],
        log_path: Path,
        cwd: Path | None,
        timeouts: StopTimeouts,
    ) -> None:
        self.name = name
        self.argv = tuple(argv)
        self.log_path = log_path
        self._env = dict(env)
        self._cwd = cwd
        self._timeouts = timeouts
        self._popen: subprocess.Popen[bytes] | None = None
        self._spawn()

    def _spawn(self) -> None:
        cmd = [sys.executable, "-m", *self.argv]
        with open(self.log_path, "ab") as log:
            log.write(f"--- circumnav supervisor: starting {' '.join(cmd)}\n".encode())
            log.flush()
            try:
                with _sigint_reaches_children():
                    self._popen = subprocess.Popen(
                        cmd,
                        stdin=subprocess.DEVNULL,
                        stdout=log,
                        stderr=subprocess.STDOUT,
                        env=self._env,
                        cwd=self._cwd,
                        start_new_session=True,
                    )
            except OSError as exc:
                raise SupervisorError(f"{self.name}: cannot start {cmd}: {exc}") from exc

    @property
    def popen(self) -> subprocess.Popen[bytes]:
        assert self._popen is not None
        return self._popen

    @property
    def pid(self) -> int:
        """PID of the child, which is also its process-group and session id."""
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
        """The last ``max_lines`` lines of the child's log."""
        try:
            data = self.log_path.read_bytes()[-16384:]
        except OSError:
            return ""
        return "\n".join(data.decode("utf-8", "replace").splitlines()[-max_lines:])

    def wait_ready(self, probe: Callable[[], bool], timeout: float, poll_s: float = POLL_S) -> None:
        """Poll ``probe`` until it returns True; raise :class:`ChildNotReady` if the child
        exits first or ``timeout`` [s] passes, with the tail of the child's log."""
        deadline = time.monotonic() + timeout
        while True:
            if probe():
                return
            rc = self.popen.poll()
            if rc is not None:
                raise ChildNotReady(
                    f"{self.name} exited with code {rc} before it was ready; "
                    f"tail of {self.log_path}:\n{self.log_tail()}"
                )
            if time.monotonic() >= deadline:
                raise ChildNotReady(
                    f"{self.name} (pid {self.pid}) not ready within {timeout} s; "
                    f"tail of {self.log_path}:\n{self.log_tail()}"
                )
            time.sleep(poll_s)

    def kill(self, sig: int = signal.SIGKILL) -> None:
        """Send ``sig`` to the child's process group (fault injection); does not wait.

        Nothing is sent once the group is gone, so a reused PID is never signalled.
        """
        if self._gone():
            return
        with contextlib.suppress(ProcessLookupError):
            os.killpg(self.pid, sig)

    def stop(self) -> int | None:
        """SIGINT, bounded wait, SIGTERM, bounded wait, SIGKILL, until the group is gone.

        Returns the child's exit code (``-signal`` if a signal ended it). A stopped (SIGSTOP)
        group is continued after SIGINT and SIGTERM so it can handle them. Raises
        :class:`SupervisorError` if processes survive SIGKILL.
        """
        t = self._timeouts
        for sig, wait_s in (
            (signal.SIGINT, t.sigint_s),
            (signal.SIGTERM, t.sigterm_s),
            (signal.SIGKILL, t.sigkill_s),
        ):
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
        with contextlib.suppress(OSError), open(self.log_path, "ab") as log:
            log.write(f"\n--- circumnav supervisor: {self.name} exited with {rc}\n".encode())
        return rc

    def _gone(self) -> bool:
        return self.popen.poll() is not None and not _group_alive(self.pid)

    def restart(self) -> None:
        """Stop the child (as :meth:`stop`) and start it again with the same command.

        The PID changes; readiness must be probed again (see :func:`ready_file`).
        """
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

    While the block runs, SIGTERM to the supervisor raises ``SystemExit(143)`` so that teardown
    runs (only when used from the main thread; the previous handler is restored after).
    During teardown SIGINT and SIGTERM are deferred: the teardown itself is bounded.
    """

    def __init__(
        self,
        log_dir: str | os.PathLike[str],
        timeouts: StopTimeouts | None = None,
        handle_sigterm: bool = True,
    ) -> None:
        self.log_dir = Path(log_dir)
        self.timeouts = timeouts or StopTimeouts()
        self.children: dict[str, Child] = {}
        self._stack = contextlib.ExitStack()
        self._handle_sigterm = handle_sigterm
        self._previous: Any = None  # SIGTERM handler before __enter__
        self._installed = False

    def __enter__(self) -> Supervisor:
        if self._handle_sigterm and threading.current_thread() is threading.main_thread():
            self._previous = signal.signal(signal.SIGTERM, _raise_system_exit)
            self._installed = True
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    def start(
        self,
        name: str,
        argv: Sequence[str],
        env: Mapping[str, str] | None = None,
        log_dir: str | os.PathLike[str] | None = None,
        cwd: str | os.PathLike[str] | None = None,
    ) -> Child:
        """Run ``sys.executable -m argv[0] argv[1:]`` as child ``name``.

        ``env`` adds to (and overrides) the supervisor's environment; PYTHONUNBUFFERED=1 is set
        so that the log is current. Output goes to ``<log_dir>/<name>.log`` (appended).
        """
        if name in self.children and self.children[name].alive():
            raise SupervisorError(f"a child named {name!r} is already running")
        if not argv:
            raise SupervisorError(f"{name}: argv must start with a module name")
        directory = Path(log_dir) if log_dir is not None else self.log_dir
        directory.mkdir(parents=True, exist_ok=True)
        # not this process's own ZENOH_RUNTIME: each child applies its zenoh.runtime
        inherited = zenoh_runtime.child_environ(os.environ)
        full_env = {**inherited, "PYTHONUNBUFFERED": "1", **(env or {})}
        child = Child(
            name,
            argv,
            full_env,
            directory / f"{name}.log",
            Path(cwd) if cwd is not None else None,
            self.timeouts,
        )
        self.children[name] = child
        self._stack.callback(self._stop_if_running, child)
        return child

    def stop_all(self, order: Sequence[str] = ()) -> dict[str, int | None]:
        """Stop the children named in ``order`` one by one, then the others, last started first.

        Returns exit codes by name. Every child is stopped even if stopping one fails; the
        first failure is raised afterwards.
        """
        unknown = [n for n in order if n not in self.children]
        if unknown:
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
        """Stop every child (last started first), deferring SIGINT/SIGTERM meanwhile.

        A signal deferred during teardown is delivered once teardown is done (SIGTERM as
        ``SystemExit(143)`` if the supervisor handled SIGTERM).
        """
        deferred: list[int] = []
        saved: dict[int, Any] = {}
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                saved[sig] = signal.signal(sig, lambda s, _f: deferred.append(s))
        handled_sigterm = self._installed
        try:
            self._stack.close()
        finally:
            for sig, handler in saved.items():
                signal.signal(sig, handler)
            if self._installed:
                signal.signal(signal.SIGTERM, self._previous)
                self._installed = False
        if signal.SIGTERM in deferred and handled_sigterm:
            raise SystemExit(128 + signal.SIGTERM)
        for sig in dict.fromkeys(deferred):
            signal.raise_signal(sig)

    @staticmethod
    def _stop_if_running(child: Child) -> None:
        if not child._gone():
            child.stop()


def _raise_system_exit(signum: int, _frame: FrameType | None) -> None:
    raise SystemExit(128 + signum)


def ready_file(path: str | os.PathLike[str], child: Child | None = None) -> Callable[[], bool]:
    """Probe: the file exists (and, with ``child``, names the child's current PID: either the
    bare PID of :func:`write_ready_file` or JSON with a ``pid`` field, as
    ``deploy.base.session.write_ready`` writes it).

    Checking the PID makes the probe safe across :meth:`Child.restart`, where a stale file of
    the previous run is left behind.
    """
    p = Path(path)

    def probe() -> bool:
        try:
            text = p.read_text(encoding="utf-8").strip()
        except OSError:
            return False
        if child is None:
            return True
        if text.startswith("{"):
            try:
                return int(json.loads(text).get("pid", -1)) == child.pid
            except (ValueError, AttributeError):
                return False
        return text == str(child.pid)

    return probe


def write_ready_file(path: str | os.PathLike[str]) -> None:
    """Child side of :func:`ready_file`: atomically write this process's PID to ``path``."""
    p = Path(path)
    tmp = p.with_name(f".{p.name}.{os.getpid()}.tmp")
    tmp.write_text(f"{os.getpid()}\n", encoding="utf-8")
    os.replace(tmp, p)


def tcp_port(port: int, host: str = "127.0.0.1", timeout_s: float = 0.2) -> Callable[[], bool]:
    """Probe: a TCP connection to ``host:port`` succeeds (it is closed at once)."""

    def probe() -> bool:
        try:
            with socket.create_connection((host, port), timeout=timeout_s):
                return True
        except OSError:
            return False

    return probe

"""deploy.base.realtime: the world and the radios ask for SCHED_FIFO, and run on without it."""

from __future__ import annotations

import os
import threading
from collections.abc import Callable
from typing import TypeVar

import pytest

from deploy.base import realtime
from deploy.base.config import load_config
from deploy.base.typed_config import ConfigError

T = TypeVar("T")


def in_thread(fn: Callable[[], T]) -> T:
    """Run ``fn`` in a fresh thread (a policy set there dies with it) and return its result."""
    out: list[T] = []
    t = threading.Thread(target=lambda: out.append(fn()))
    t.start()
    t.join(10)
    return out[0]


def test_priority_zero_asks_for_nothing() -> None:
    assert in_thread(lambda: (realtime.apply(0, "world"), realtime.policy())) == ("other", "other")


@pytest.mark.skipif(os.geteuid() != 0, reason="SCHED_FIFO needs CAP_SYS_NICE")
def test_fifo_is_applied_and_inherited_by_threads_started_later() -> None:
    def run() -> tuple[str, str, str]:
        got = realtime.apply(10, "world")
        child: list[str] = []
        t = threading.Thread(target=lambda: child.append(realtime.policy()))
        t.start()
        t.join(10)
        return got, realtime.policy(), child[0]

    assert in_thread(run) == ("fifo", "fifo", "fifo")
    assert realtime.policy() == "other"  # the test's own thread is untouched


def test_a_refusal_warns_and_runs_on(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    def refuse(*_: object) -> None:
        raise PermissionError(1, "Operation not permitted")

    monkeypatch.setattr(os, "sched_setscheduler", refuse)
    assert realtime.apply(10, "radio radio0") == "other"
    err = capsys.readouterr().err
    assert "radio radio0: cannot run under SCHED_FIFO at priority 10" in err
    assert "Operation not permitted" in err and "sched.fifo_priority = 0" in err


def test_config_default_and_bounds() -> None:
    assert load_config(None, {}).sched.fifo_priority == 10
    assert load_config(None, {"sched.fifo_priority": "0"}).sched.fifo_priority == 0
    with pytest.raises(ConfigError, match=r"sched.fifo_priority = 100: expected an integer in"):
        load_config(None, {"sched.fifo_priority": "100"})

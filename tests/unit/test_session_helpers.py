"""The shells' shared helpers: stop signals installed and restored, JSON files written whole."""

from __future__ import annotations

import json
import os
import signal
from pathlib import Path

from deploy.base.session import on_stop_signals, write_json


def test_sigterm_calls_stop_until_the_handlers_are_restored() -> None:
    before = signal.getsignal(signal.SIGTERM)
    calls: list[int] = []
    restore = on_stop_signals(lambda: calls.append(1))
    try:
        os.kill(os.getpid(), signal.SIGTERM)
        assert calls == [1]
    finally:
        restore()
    assert signal.getsignal(signal.SIGTERM) is before


def test_write_json_leaves_the_whole_file_and_no_temporary(tmp_path: Path) -> None:
    path = tmp_path / "world.json"
    write_json(path, {"b": 1, "a": [2]}, sort_keys=True)
    assert json.loads(path.read_text()) == {"a": [2], "b": 1}
    assert [p.name for p in tmp_path.iterdir()] == ["world.json"]

"""Fixtures that run whole fleets of real OS processes on loopback."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import psutil
import pytest

from deploy.config import DeployConfig, load_config
from deploy.ports import free_port, free_udp_block, loopback_overrides  # noqa: F401


def fleet_config(n: int = 5, **overrides: str) -> DeployConfig:
    """A loopback fleet on per-test ports; ``overrides`` are dotted config keys."""
    base = loopback_overrides(n)
    base.update({k.replace("__", "."): v for k, v in overrides.items()})
    return load_config(None, base)


@pytest.fixture
def run_dir(tmp_path: Path) -> Iterator[Path]:
    yield tmp_path / "run"


def thread_names(pid: int) -> list[str]:
    """Names of process ``pid``'s threads (Zenoh's are ``app-0``, ``rx-1``, ...)."""
    names = []
    for t in psutil.Process(pid).threads():
        with open(f"/proc/{pid}/task/{t.id}/comm") as fh:
            names.append(fh.read().strip())
    return names

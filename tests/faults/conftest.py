"""Fixtures of the network-fault suite (tests/faults/test_faults.py).

The baseline runs (no fault) are made once per module and shared: one on the virtual clock for
the virtual scenarios, one of real processes for the others.  Every row a test produces is collected and printed as the fault table at the end of
the session (and written to ``<tmp>/faults.md``).  Fixture names start with ``fault_`` so they
do not collide with other suites in this folder.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from deploy import faults

ROWS: list[faults.FaultResult] = []


@pytest.fixture(scope="module")
def fault_out(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Folder of this module's run folders."""
    return tmp_path_factory.mktemp("faults")


@pytest.fixture(scope="module")
def fault_table(fault_out: Path) -> Iterator[list[faults.FaultResult]]:
    """Rows of the module's scenarios; written to ``faults.md`` when the module is done."""
    rows: list[faults.FaultResult] = []
    yield rows
    ROWS.extend(rows)
    if rows:
        (fault_out / "faults.md").write_text(faults.table_block(rows, "pytest tests/faults") + "\n")


@pytest.fixture(scope="module")
def fault_baseline(
    fault_out: Path, fault_table: list[faults.FaultResult]
) -> faults.RunRecord:
    """The fleet without a fault (seed faults.SEED), run once for the module; its row is
    the table's first, and it must pass (else every comparison is void)."""
    base = faults.run_baseline(faults.SEED, fault_out)
    row = faults.baseline_row(base)
    fault_table.append(row)
    assert row.outcome == "pass", "\n".join(f"{c.name}: {c.detail}" for c in row.failed())
    return base


@pytest.fixture(scope="module")
def fault_virtual_baseline(
    fault_out: Path, fault_table: list[faults.FaultResult]
) -> faults.RunRecord:
    """The fleet without a fault on the virtual clock (seed faults.SEED): the reference of
    the virtual scenarios; it must pass too."""
    base = faults.run_virtual_baseline(faults.SEED, fault_out)
    row = faults.baseline_row(base)
    fault_table.append(row)
    assert row.outcome == "pass", "\n".join(f"{c.name}: {c.detail}" for c in row.failed())
    return base


def pytest_terminal_summary(terminalreporter: Any) -> None:
    if ROWS:
        terminalreporter.section("network-fault table")
        terminalreporter.write_line(faults.format_table(ROWS))

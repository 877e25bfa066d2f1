"""Fixtures of the network-fault suite (tests/faults/test_faults.py).

The baseline runs (no fault) are shared: one of real processes per module for the process
scenarios, and one on the virtual clock for the whole session (a virtual run is a function of
(config, seed): the virtual scenarios here and tests/faults/test_virtual_faults.py read the same
flight).  Every row a test produces is collected and printed as the fault table at the end of
the session (and written to ``<tmp>/faults.md``).  Fixture names start with ``fault_`` so they
do not collide with other suites in this folder.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from deploy.faults import analysis, cloud_agents, results, runner, settings, suite

ROWS: list[results.FaultResult] = []
WORKER_LINES: list[str] = []  # the rows of pytest-xdist workers, as table lines


@pytest.fixture(scope="module")
def fault_out(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Folder of this module's run folders."""
    return tmp_path_factory.mktemp("faults")


@pytest.fixture(scope="module")
def fault_table(fault_out: Path) -> Iterator[list[results.FaultResult]]:
    """Rows of the module's scenarios; written to ``faults.md`` when the module is done."""
    rows: list[results.FaultResult] = []
    yield rows
    ROWS.extend(rows)
    if rows:
        (fault_out / "faults.md").write_text(suite.table_block(rows, "pytest tests/faults") + "\n")


@pytest.fixture(scope="module")
def fault_baseline(fault_out: Path, fault_table: list[results.FaultResult]) -> runner.RunRecord:
    """The fleet without a fault (seed settings.SEED), run once for the module; its row is
    the table's first, and it must pass (else every comparison is void)."""
    base = cloud_agents.run_baseline(settings.SEED, fault_out)
    row = cloud_agents.baseline_row(base)
    fault_table.append(row)
    assert row.outcome == "pass", "\n".join(f"{c.name}: {c.detail}" for c in row.failed())
    return base


@pytest.fixture(scope="session")
def fault_virtual_flight(tmp_path_factory: pytest.TempPathFactory) -> runner.RunRecord:
    """The fleet without a fault on the virtual clock (seed settings.SEED), flown once for the
    session (read it, never change it)."""
    out = tmp_path_factory.mktemp("virtual_baseline")
    return cloud_agents.run_virtual_baseline(settings.SEED, out)


@pytest.fixture(scope="module")
def fault_virtual_baseline(
    fault_virtual_flight: runner.RunRecord, fault_table: list[results.FaultResult]
) -> runner.RunRecord:
    """:func:`fault_virtual_flight` as the reference of the module's virtual scenarios: its row
    joins the module's table, and it must pass too."""
    row = cloud_agents.baseline_row(fault_virtual_flight)
    fault_table.append(row)
    assert row.outcome == "pass", "\n".join(f"{c.name}: {c.detail}" for c in row.failed())
    return fault_virtual_flight


def pytest_sessionfinish(session: pytest.Session) -> None:
    """On a pytest-xdist worker: hand this worker's rows to the controller."""
    out = getattr(session.config, "workeroutput", None)
    if out is not None:
        out["fault_rows"] = analysis.format_table(ROWS).splitlines()[2:]


@pytest.hookimpl(optionalhook=True)
def pytest_testnodedown(node: Any, error: Any) -> None:
    """On the controller: the rows of a worker that finished."""
    WORKER_LINES.extend(getattr(node, "workeroutput", {}).get("fault_rows", []))


def pytest_terminal_summary(terminalreporter: Any) -> None:
    table = analysis.format_table(ROWS).splitlines()  # a header of two lines, then the rows
    if len(table) > 2 or WORKER_LINES:
        terminalreporter.section("network-fault table")
        terminalreporter.write_line("\n".join([*table, *WORKER_LINES]))

"""Unit tests of cloud.table: the rules of Table I, table-driven, and the counters."""

from __future__ import annotations

import math

import pytest

from agent.core.row import CloudRow
from cloud.table import REJECT_REASONS, Accept, Reject, RowTable, judge

N = 5
STORED = CloudRow(2, 10.0, (0.0, 1.0), 0.5, 11.0)


def row(agent: int = 2, tau: float = 10.0, omega: float = 0.5, **kw: float) -> CloudRow:
    phi = (kw.pop("phi_x", 0.0), kw.pop("phi_y", 1.0))
    return CloudRow(agent, tau, phi, omega, kw.pop("tau_next", tau + 1.0))


JUDGE_CASES = [
    # (name, stored, incoming, verdict)
    ("first row", None, row(), Accept(changed=True)),
    ("newer row", STORED, row(tau=10.5), Accept(changed=True)),
    ("much newer row", STORED, row(tau=1e6), Accept(changed=True)),
    ("identical retry", STORED, row(), Accept(changed=False)),
    ("same tau other omega", STORED, row(omega=0.6), Reject("conflict")),
    ("same tau other phi", STORED, row(phi_x=1.0, phi_y=0.0), Reject("conflict")),
    ("same tau other tau_next", STORED, row(tau_next=12.0), Reject("conflict")),
    ("older row", STORED, row(tau=9.99), Reject("stale")),
    ("older identical omega", STORED, row(tau=-1.0), Reject("stale")),
    ("agent 0", None, row(agent=0), Reject("bad_agent")),
    ("agent n+1", None, row(agent=N + 1), Reject("bad_agent")),
    ("agent n", None, row(agent=N), Accept(changed=True)),
    ("agent 1", None, row(agent=1), Accept(changed=True)),
    ("bool agent", None, CloudRow(True, 1.0, (1.0, 0.0), 0.1, 2.0), Reject("bad_agent")),  # type: ignore[arg-type]
    ("NaN tau", None, row(tau=math.nan, tau_next=1.0), Reject("non_finite")),
    ("NaN tau against stored", STORED, row(tau=math.nan, tau_next=1.0), Reject("non_finite")),
    ("inf tau", STORED, row(tau=math.inf, tau_next=1.0), Reject("non_finite")),
    ("NaN omega", STORED, row(tau=11.0, omega=math.nan), Reject("non_finite")),
    ("inf tau_next", STORED, row(tau=11.0, tau_next=math.inf), Reject("non_finite")),
    ("NaN phi", STORED, row(tau=11.0, phi_x=math.nan), Reject("non_finite")),
    ("-inf phi", None, row(phi_y=-math.inf), Reject("non_finite")),
]


@pytest.mark.parametrize(("name", "stored", "incoming", "verdict"), JUDGE_CASES, ids=lambda x: x)
def test_judge(
    name: str, stored: CloudRow | None, incoming: CloudRow, verdict: Accept | Reject
) -> None:
    assert judge(N, stored, incoming) == verdict


def test_reject_reasons_are_all_reachable() -> None:
    reached = {v.reason for *_, v in JUDGE_CASES if isinstance(v, Reject)}
    assert reached == set(REJECT_REASONS)


def test_apply_stores_the_newest_and_counts() -> None:
    table = RowTable(N)
    assert table.get(2) is None
    assert table.apply(row(tau=1.0)) == Accept(True)
    assert table.apply(row(tau=3.0)) == Accept(True)
    assert table.apply(row(tau=3.0)) == Accept(False)
    assert table.apply(row(tau=2.0)) == Reject("stale")
    assert table.apply(row(tau=3.0, omega=9.0)) == Reject("conflict")
    assert table.apply(row(agent=7)) == Reject("bad_agent")
    assert table.apply(row(agent=4, tau=math.nan)) == Reject("non_finite")
    assert table.apply(row(agent=4, tau=0.5)) == Accept(True)
    assert table.get(2) == row(tau=3.0)
    assert table.rows() == {2: row(tau=3.0), 4: row(agent=4, tau=0.5)}
    assert table.counters() == {
        "accepted": 3,
        "duplicates": 1,
        "rejected.bad_agent": 1,
        "rejected.non_finite": 1,
        "rejected.conflict": 1,
        "rejected.stale": 1,
    }


def test_rejected_rows_leave_the_table_unchanged() -> None:
    table = RowTable(N, {2: STORED})
    for incoming in (row(tau=9.0), row(omega=0.7), row(tau=math.nan, tau_next=0.0)):
        table.apply(incoming)
    assert table.rows() == {2: STORED}


def test_rows_returns_a_copy() -> None:
    table = RowTable(N, {2: STORED})
    table.rows().clear()
    assert table.get(2) == STORED


def test_counters_start_at_zero() -> None:
    counters = RowTable(N).counters()
    assert set(counters) == {"accepted", "duplicates"} | {f"rejected.{r}" for r in REJECT_REASONS}
    assert all(v == 0 for v in counters.values())


def test_any_arrival_order_ends_with_the_newest_row() -> None:
    rows = [row(tau=float(t)) for t in (3, 1, 4, 1, 5, 9, 2, 6)]
    table = RowTable(N)
    for r in rows:
        table.apply(r)
    assert table.get(2) == row(tau=9.0)


@pytest.mark.parametrize(
    "start",
    [
        {7: row(agent=7)},  # outside the fleet
        {3: row(agent=2)},  # keyed under the wrong agent
        {2: row(tau=math.nan, tau_next=0.0)},
    ],
)
def test_starting_rows_must_fit_the_fleet(start: dict[int, CloudRow]) -> None:
    with pytest.raises(ValueError):
        RowTable(N, start)


@pytest.mark.parametrize("n", [0, -1, 2.0])
def test_fleet_size_must_be_positive_int(n: int) -> None:
    with pytest.raises(ValueError):
        RowTable(n)


def test_service_times_report_the_window_and_the_run() -> None:
    """The cloud's service-time figures: per window (reset by each snapshot) and per run."""
    from cloud.service import ServiceTimes

    st = ServiceTimes()
    for k in range(100):
        st.record(1e-4 * (k + 1))  # 0.1 .. 10 ms
    first = st.snapshot()
    assert first["serve_p50_ms"] == 5.1 and first["serve_p99_ms"] == 10.0
    assert first["serve_max_ms"] == 10.0 and first["served"] == 100
    st.record(0.002)
    second = st.snapshot()
    assert second["serve_max_ms"] == 2.0 and second["serve_max_total_ms"] == 10.0
    assert st.snapshot()["serve_max_ms"] == 0.0  # an empty window
    run = st.summary()
    assert run["served"] == 101 and run["serve_max_ms"] == 10.0 and run["serve_p50_ms"] == 5.0

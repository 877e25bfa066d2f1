"""The pure helpers the fault suite's checks rest on (table-driven, fast): acknowledged uploads,
starved-machine re-runs, row problems, recovery times, the supervisor's records, the table."""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path

import pytest

from agent.core.geometry import TWO_PI
from agent.core.row import CloudRow
from deploy.faults import (
    analysis,
    checks,
    cloud_agents,
    rerun,
    results,
    runner,
    settings,
    suite,
)
from deploy.faults.analysis import AccessInfo
from deploy.faults.results import Check, FaultResult

INF = math.inf
T = 0.25  # request timeout [s] of the cases below


# =========================================================================== pure helpers


@pytest.mark.parametrize(
    ("accesses", "retries", "ends", "rejects", "expected"),
    [
        # one upload, nothing retried, the agent lived on: acknowledged by 1.25
        ([1.0], [], [(9.0, INF)], [], [(1.0, 1.25)]),
        # retried once, then quiet until the next access: acknowledged by retry + T
        ([1.0, 2.0], [1.25], [(9.0, INF)], [], [(1.0, 1.5), (2.0, 2.25)]),
        # retried until superseded: never acknowledged
        ([1.0, 2.0], [1.25, 1.5, 1.75], [(9.0, INF)], [], [(2.0, 2.25)]),
        # superseded before its deadline: unknown, not counted
        ([1.0, 1.2], [], [(9.0, INF)], [], [(1.2, 1.45)]),
        # killed 0.1 s after the access; an access while dying is never counted
        ([1.0, 1.15, 2.0], [], [(1.1, 1.2), (9.0, INF)], [], [(2.0, 2.25)]),
        # rejected by the cloud
        ([1.0], [], [(9.0, INF)], [1.1], []),
        # made after the stop began (the agent may have been stopping): not counted
        ([1.0, 9.5], [], [(9.0, INF)], [], [(1.0, 1.25)]),
        # too close to the stop to tell
        ([8.8], [], [(9.0, INF)], [], []),
    ],
)
def test_acked_uploads(accesses, retries, ends, rejects, expected):
    got = analysis.acked_uploads(accesses, retries, ends, T, rejects, margin=0.1)
    assert len(got) == len(expected)
    for g, e in zip(got, expected, strict=True):  # pytest >= 9.2: approx takes flat sequences
        assert tuple(g) == pytest.approx(tuple(e))


@pytest.mark.parametrize(
    ("world", "steal", "stalled"),
    [
        ({"tick.ticks": 6000, "tick.overruns": 44, "tick.late_mean_ms": 0.56}, 0.4, None),  # 0.73 %
        ({"tick.ticks": 6000, "tick.overruns": 3, "tick.late_mean_ms": 0.2}, 0.4, None),  # quiet
        # starved throughout, though late by 1.7 ms on average only
        ({"tick.ticks": 6659, "tick.overruns": 443, "tick.late_mean_ms": 1.71}, 12.5, "starved"),
        ({"tick.ticks": 6000, "tick.overruns": 10, "tick.late_mean_ms": 3.5}, 12.5, "stalled"),
        ({"tick.ticks": 6000, "tick.skipped_steps": 40}, 12.5, "stalled"),
        # the world's loop on time, but the hypervisor took an eighth of the CPUs
        ({"tick.ticks": 6000, "tick.overruns": 3, "tick.late_mean_ms": 0.2}, 12.5, "hypervisor"),
        ({"tick.ticks": 6000, "tick.overruns": 3, "tick.late_mean_ms": 0.2}, None, None),
        ({}, 0.4, None),  # the world left no metrics: nothing to tell a stall by
    ],
)
def test_a_run_on_a_starved_machine_is_told_apart(world, steal, stalled):
    from types import SimpleNamespace

    extras = {} if steal is None else {"steal_pct": steal}
    why = runner.machine_stall(SimpleNamespace(processes={"world": {"main": world}}, extras=extras))
    assert (why is None) == (stalled is None)
    if stalled:
        assert stalled in why and "hypervisor took 12.5 %" in why


QUIET_WORLD = {"tick.ticks": 6000, "tick.overruns": 3, "tick.late_mean_ms": 0.2}


@pytest.mark.parametrize(
    ("ready_at_s", "stalled"),
    [(-2.2, False), (0.0, False), (math.nan, False), (6.1, True)],  # NaN: no start recorded
)
def test_a_fleet_ready_only_after_t0_is_a_starved_start_up(ready_at_s, stalled):
    from types import SimpleNamespace

    extras = {"steal_pct": 0.4, "ready_at_s": ready_at_s}
    rec = SimpleNamespace(processes={"world": {"main": QUIET_WORLD}}, extras=extras)
    why = runner.machine_stall(rec)
    assert (why is not None) == stalled
    if stalled:
        assert why.startswith("the fleet was ready 6.1 s after t = 0 (its start-up starved)")


def _row_of(
    outcome: str, stalls: tuple[str, ...] = (), wall_s: float = 10.0, notes: str = "n"
) -> FaultResult:
    checks = (results.Check("formation", outcome == "pass", "0.127 m"),)
    return FaultResult("x", "p", outcome, math.nan, 0, 0, notes, checks, wall_s, "d", stalls)


@pytest.mark.parametrize(
    ("rows", "made", "kept_note"),
    [
        # a pass stands, starved or not; a failure on a machine that kept up stands
        ([_row_of("pass", ("x: the hypervisor took 30 %",))], 1, None),
        ([_row_of("fail")], 1, None),
        ([_row_of("skip", ("x: starved",))], 1, None),
        # a failure on a starved machine is made again, until it passes ...
        (
            [_row_of("fail", ("x_synced: machine starved (6.4 %)",)), _row_of("pass")],
            2,
            "made 2x: attempt 1 failed formation on a starved machine (x_synced: machine starved "
            "(6.4 %)), the next waited: quiet after 2 s",
        ),
        # ... or fails on a quiet one, or no re-run is left: the last is kept
        ([_row_of("fail", ("a",)), _row_of("fail")], 2, "made 2x"),
        (
            [
                _row_of("fail", ("a",)),
                _row_of("fail", ("b",)),
                _row_of("fail", ("c",)),
                _row_of("pass"),
            ],
            3,
            "made 3x",
        ),
    ],
)
def test_a_scenario_that_failed_on_a_starved_machine_is_made_again(tmp_path, rows, made, kept_note):
    outs: list[Path] = []
    waits: list[int] = []

    def attempt(out: Path) -> FaultResult:
        outs.append(out)
        return rows[len(outs) - 1]

    def wait() -> str:
        waits.append(1)
        return "quiet after 2 s"

    _, row, note = rerun.until_judged(attempt, lambda r: r, tmp_path, reruns=2, wait=wait)
    assert outs == [tmp_path] + [tmp_path / f"rerun{k}" for k in range(1, made)]
    assert len(waits) == made - 1
    assert row.outcome == rows[made - 1].outcome
    if kept_note is None:
        assert note == "" and row == rows[0]
    else:
        assert row.notes == f"n; {note}" and note.startswith(kept_note)
        assert row.wall_s == pytest.approx(10.0 * made)  # every attempt's time is counted


def test_only_process_flown_scenarios_are_made_again_if_they_failed_on_a_starved_machine():
    """A virtual run does not depend on the machine's load: nothing to make again."""
    for name, (fn, kind) in suite.SCENARIOS.items():
        assert hasattr(fn, "__wrapped__") == (kind == "processes"), name
    assert {k for _, k in suite.SCENARIOS.values()} == {"virtual", "processes", None}


def test_the_steal_time_is_read_where_the_kernel_gives_it():
    """/proc/stat's first line: cpu user nice system idle iowait irq softirq steal ..."""
    fields = (
        Path("/proc/stat").read_text().split("\n")[0].split() if Path("/proc/stat").exists() else []
    )
    steal = runner.steal_s()
    if len(fields) > 8:
        import os

        assert steal == pytest.approx(int(fields[8]) / os.sysconf("SC_CLK_TCK"), abs=1.0)
    else:
        assert steal is None


def test_a_re_run_waits_for_a_quiet_machine():
    """After a starved run the next waits until 1 ms sleeps wake on time again and the
    hypervisor leaves the CPUs alone (a storm can last minutes: a re-run made at once would
    meet the same one)."""
    busy = {"oversleep_p99_ms": 12.0, "stalls_over_10ms": 30}
    stalled_once = {"oversleep_p99_ms": 0.3, "stalls_over_10ms": 1}
    quiet = {"oversleep_p99_ms": 0.2, "stalls_over_10ms": 0}
    seen = iter([busy, stalled_once, quiet, busy])
    calls: list[float] = []

    def probe(duration: float) -> dict:
        calls.append(duration)
        return next(seen)

    got = runner.wait_for_quiet(60.0, probe, steal=lambda: None)
    assert len(calls) == 3 and got.startswith("quiet after")
    # it gives up after max_wait_s and says so; the re-run is made anyway
    got = runner.wait_for_quiet(0.0, lambda d: busy, steal=lambda: None)
    assert got.startswith("still busy") and "12.00 ms" in got
    # sleeps on time, but the hypervisor took 40 % of the CPUs meanwhile: not quiet
    stolen = iter([100.0, 101.0])  # 1 CPU s stolen during a probe that took microseconds

    got = runner.wait_for_quiet(0.0, lambda d: quiet, steal=lambda: next(stolen))
    assert got.startswith("still busy") and "the hypervisor took" in got
    unstolen = iter([100.0, 100.0])
    got = runner.wait_for_quiet(0.0, lambda d: quiet, steal=lambda: next(unstolen))
    assert got.startswith("quiet after") and "the hypervisor took 0 %" in got


def _row(agent: int, tau: float, omega: float = 1.7, tau_next: float = 0.0) -> CloudRow:
    return CloudRow(agent, tau, (1.0, 0.0), omega, tau_next)


@pytest.mark.parametrize(
    ("rows", "acked", "announced", "problems"),
    [
        ({1: _row(1, 5.0)}, {1: [4.0, 5.0]}, {}, 0),  # up to date
        ({1: _row(1, 6.0)}, {1: [5.0]}, {}, 0),  # newer than acknowledged: fine
        ({1: _row(1, 4.0)}, {1: [5.0]}, {}, 1),  # an acknowledged row lost
        ({}, {1: [5.0]}, {}, 1),  # the whole row lost
        ({}, {1: []}, {}, 0),  # nothing acknowledged, nothing owed
        ({1: _row(1, 5.0, 1.7, 5.7)}, {1: [5.0]}, {1: [AccessInfo(5.0, 1.2, 1.7, 5.7)]}, 0),
        ({1: _row(1, 5.0, 1.8, 5.7)}, {1: [5.0]}, {1: [AccessInfo(5.0, 1.2, 1.7, 5.7)]}, 1),
        (
            {1: _row(1, 5.0, 1.70004, 5.7003)},
            {1: [5.0]},
            {1: [AccessInfo(5.0, 1.2, 1.7, 5.7)]},
            0,
        ),  # within the printed precision
    ],
)
def test_row_problems(rows, acked, announced, problems):
    assert len(analysis.row_problems(rows, acked, announced)) == problems


def _series(errors: Mapping[float, float], t1: float = 20.0, dt: float = 0.05):
    """Angle error e(t) on every β (distances exact), from a step table {t_from: e}."""
    out = []
    steps = sorted(errors.items())
    for k in range(int(t1 / dt) + 1):
        t = k * dt
        e = [v for t0, v in steps if t0 <= t][-1]
        out.append((t, [0.0] * 5, [TWO_PI / 5 + e] * 5))
    return out


@pytest.mark.parametrize(
    ("errors", "t_start", "t_end", "expected"),
    [
        ({0.0: 0.0}, 5.0, 8.0, 0.0),  # never left the formation
        ({0.0: 0.0, 6.0: 0.5, 10.0: 0.0}, 5.0, 8.0, 2.0),  # back at 10 s, fault ended at 8 s
        ({0.0: 0.0, 6.0: 0.5}, 5.0, 8.0, math.nan),  # never back
        ({0.0: 0.0, 6.0: 0.5, 10.0: 0.0, 15.0: 0.5, 15.1: 0.0}, 5.0, 8.0, 2.0),  # 0.1 s blip
        ({0.0: 0.0, 6.0: 0.5, 10.0: 0.0, 15.0: 0.5, 16.0: 0.0}, 5.0, 8.0, 8.0),  # 1 s relapse
    ],
)
def test_recovery_time(errors, t_start, t_end, expected):
    got = analysis.recovery_time(_series(errors), t_start, t_end, 5, 1.0, 0.1)
    if math.isnan(expected):
        assert math.isnan(got)
    else:
        assert got == pytest.approx(expected, abs=0.06)


def test_window_errors_quantile_ignores_a_short_excursion():
    ser = _series({0.0: 0.01, 10.0: 0.5, 10.2: 0.01})
    assert analysis.window_errors(ser, 8.0, 13.0, 5)[1] == pytest.approx(0.5)
    assert analysis.window_errors(ser, 8.0, 13.0, 5, 0.9)[1] == pytest.approx(0.01)
    assert analysis.window_errors(ser, 30.0, 31.0, 5) is None


def _record(clock_of_3: float) -> runner.RunRecord:
    """A finished run of 5 in memory: a biased ring, agent 3's clock ``clock_of_3`` s ahead
    (its telemetry stamps against their arrival), the world having followed two steps."""
    from types import SimpleNamespace

    from deploy.base import wire

    gaps = [1.0, 1.0, 2.287, 1.0, 1.0]  # agent 3's gap 1.03 rad too wide
    series = [(t * 0.1, [0.0] * 5, gaps) for t in range(300)]
    acc = {
        i: [AccessInfo(29.0, 1.5, 2.0, 29.7), AccessInfo(29.8, None, 0.5, 30.0)]
        for i in range(1, 6)
    }
    telemetry = [
        (
            wire.AgentTelemetry(
                i, t + 0.001 + (clock_of_3 if i == 3 else 0.0), 0.5, 0.0, 1.5, 2.0, 30.0, -1.0, 9, 9
            ),
            t + 0.001,
        )
        for t in (26.0, 27.0, 28.0)
        for i in range(1, 6)
    ]
    accesses = {i: [0.5 * k for k in range(60)] for i in range(1, 6)}
    accesses[2] = [0.5, 1.0, 8.0, 8.5]  # blind from 1.0 s to 8.0 s
    return runner.RunRecord(
        "x",
        runner.fault_config(settings.SEED),
        Path("/nonexistent"),
        observer=SimpleNamespace(series=lambda: series, accesses=accesses),
        probe=SimpleNamespace(accesses=acc, telemetry=telemetry),
        marks={"stop": 30.0},
        processes={
            "world": {"main": {"clock.steps": 2, "clock.step_max_ms": 812.5}},
            **{f"agent-{i}": {"clock": {"offset_s": 1e-4}} for i in range(1, 6)},
        },
    )


def test_a_failed_formation_says_what_each_agent_saw_and_its_clock():
    rec = _record(clock_of_3=0.8)
    check = checks.formation_check(rec)
    assert not check.ok
    assert "gaps at the end [rad] 1.00 1.00 2.29 1.00 1.00 (winding 1)" in check.detail
    assert "last beta_hat/omega 1: 1.50/2.00" in check.detail  # the last access with a row
    assert "3: +800.0/+0.10" in check.detail  # 0.8 s ahead, though its own sync said 0.1 ms
    assert "1: +0.0/+0.10" in check.detail
    assert "|x_hat - target| [m] 0.500" in check.detail
    assert "world 2x up to 812.5 ms" in check.detail
    assert cloud_agents.longest_blind(rec) == (2, 1.0, 7.0)


def test_a_ring_that_wound_up_is_named():
    rec = _record(0.0)
    star = [2 * TWO_PI / 5] * 5  # m = 2: every gap 4π/5, the error 2π/5 = 1.257 rad
    rec.observer.series = lambda: [(t * 0.1, [0.0] * 5, star) for t in range(300)]
    check = checks.formation_check(rec)
    assert not check.ok and "(winding 2)" in check.detail and "(1.257) rad" in check.detail


def test_a_formation_that_holds_is_reported_short():
    rec = _record(0.0)
    rec.observer.series = lambda: [(t * 0.1, [0.0] * 5, [TWO_PI / 5] * 5) for t in range(300)]
    rec.extras.clear()
    check = checks.formation_check(rec)
    assert check.ok and "gaps at the end" not in check.detail


def test_a_run_leaves_its_estimates_and_measurements_for_a_post_mortem(tmp_path: Path):
    """A CI run's folders vanish with its machine: what the checks saw must be in the files,
    not only in the table."""
    from types import SimpleNamespace

    rec = _record(0.0)
    rec.run_dir = tmp_path
    rec.observer = SimpleNamespace(poses={1: [(1.0, 2.0, 0.5)]}, events=[(2.0, 1, "start", "x")])
    rec.probe.measurements = [
        (
            11.2853,
            4,
            "next predicted at 12.167; bearing at t = 11.174, -105 ms after the latest pose",
        )
    ]
    runner.write_csv(rec)
    events = (tmp_path / "events.csv").read_text().splitlines()
    assert events[0] == "t,agent,kind,detail"
    assert (
        '11.2853,4,measurement,"next predicted at 12.167; bearing at t = 11.174, -105 ms '
        'after the latest pose"'
    ) in events
    assert sum(",access," in e for e in events) == 10  # two per agent
    tel = (tmp_path / "telemetry.csv").read_text().splitlines()
    assert tel[0] == "t,agent,x_hat,y_hat,beta_hat,omega"
    assert len(tel) == 1 + 15 and tel[1] == "26.0010,1,0.50000,0.00000,1.50000,2.00000"
    assert [float(r.split(",")[0]) for r in tel[1:]] == sorted(
        float(r.split(",")[0]) for r in tel[1:]
    )  # in time order
    assert (tmp_path / "poses.csv").read_text().splitlines()[1] == "1.0000,1,2.00000,0.50000"


@pytest.mark.parametrize("omega", [0.5, 1.757, -1.0])
def test_angular_rate_of_a_circle(omega):
    poses = [
        (k * 0.05, 2.0 + math.cos(omega * k * 0.05), 1.0 + math.sin(omega * k * 0.05))
        for k in range(200)
    ]
    assert analysis.angular_rate(poses, (2.0, 1.0), 1.0, 9.0) == pytest.approx(omega, rel=1e-6)
    assert math.isnan(analysis.angular_rate(poses, (2.0, 1.0), 20.0, 30.0))


def test_stop_and_descent_times():
    # moves at 1 m/s until 3.0 s, holds, descends from 5.0 s at 0.5 m/s
    track = []
    for k in range(160):
        t = k * 0.05
        x = min(t, 3.0)
        z = 1.0 - max(0.0, t - 5.0) * 0.5
        track.append((t, x, 0.0, z))
    assert analysis.first_still(track, 1.0) == pytest.approx(3.05)
    assert analysis.first_below(track, 1.0, 0.94) == pytest.approx(5.15)
    assert math.isnan(analysis.first_below(track, 1.0, -1.0))


@pytest.mark.parametrize(
    ("offset", "latencies"),
    [(0.06, [0.003, 0.0004, 0.02]), (-0.04, [0.0002, 0.1]), (0.0, [0.0005])],
)
def test_estimate_offset_takes_the_least_delayed_message(offset, latencies):
    arrivals = [10.0 + k for k in range(len(latencies))]
    samples = [(a - lat + offset, a) for a, lat in zip(arrivals, latencies)]
    # stamp = sender clock at sending = (arrival - latency) + offset
    assert analysis.estimate_offset(samples) == pytest.approx(offset - min(latencies))
    assert math.isnan(analysis.estimate_offset([]))


@pytest.mark.parametrize(
    ("detail", "expected"),
    [
        ("beta_hat=1.2566 omega=1.7566 tau_next=3.142", AccessInfo(2.0, 1.2566, 1.7566, 3.142)),
        ("beta_hat=none omega=0.5000 tau_next=2.100", AccessInfo(2.0, None, 0.5, 2.1)),
        (
            "beta_hat=-0.2500 omega=0.0000 tau_next=2.100 overtaken",
            AccessInfo(2.0, -0.25, 0.0, 2.1),
        ),
        ("beta_hat=x omega=1 tau_next=2", None),
        ("first pose at (1, 2)", None),
    ],
)
def test_parse_access(detail, expected):
    assert analysis.parse_access(2.0, detail) == expected


def test_off_plan_counts_accesses_that_did_not_come_when_planned():
    """The guard's phase lock shortens intervals but keeps every access on its plan; a retry
    or a re-plan does not."""

    def run(times_plans):
        probe = type(
            "P", (), {"accesses": {1: [AccessInfo(t, 1.2, 1.7, tn) for t, tn in times_plans]}}
        )()
        return type("R", (), {"probe": probe})()

    locked = [(7.5, 8.05), (8.06, 8.6), (8.61, 9.15), (9.16, 9.7)]  # 0.54 s, on plan
    assert cloud_agents.off_plan(run(locked), [1], 8.0, 10.0) == 0
    retried = [(7.5, 8.2), (8.2, 8.9), (8.5, 9.2), (9.2, 9.9)]  # one came 0.4 s early
    assert cloud_agents.off_plan(run(retried), [1], 8.0, 10.0) == 1
    assert cloud_agents.off_plan(run(retried), [1], 9.0, 10.0) == 0  # outside the window
    assert cloud_agents.off_plan(run(retried), [2], 8.0, 10.0) == 0  # no accesses of agent 2


def test_table_and_doc_block(tmp_path: Path):
    rows = [
        FaultResult("a", "p|q", "pass", 1.234, -3, 0, "n", (Check("x", True, ""),), run="virtual"),
        FaultResult("b", "r", "fail", math.nan, None, 1, "m"),
    ]
    table = analysis.format_table(rows)
    assert "| a | virtual | p/q | pass | 1.23 | -3 | 0 | n |" in table
    assert "| b | processes | r | fail | - | - | 1 | m |" in table
    doc = tmp_path / "FAULTS.md"
    doc.write_text(f"# head\n{suite.BEGIN}\nold\n{suite.END}\ntail\n")
    suite.write_doc(doc, suite.table_block(rows, "circumnav faults"))
    text = doc.read_text()
    assert text.startswith("# head\n") and text.endswith("\ntail\n")
    assert "old" not in text and "`circumnav faults`" in text and table in text
    assert rows[0].check("x").ok and rows[0].failed() == []
    with pytest.raises(KeyError):
        rows[0].check("nope")


@pytest.mark.parametrize(
    ("deaths", "restarts", "failed", "ok"),
    [
        ([("cloud", -9)], [("cloud", 9.4)], None, (True, True)),
        ([("cloud", -9)], [], None, (True, False)),  # never ready again
        ([("cloud", -9)], [("cloud", 9.4), ("cloud", 12.0)], None, (True, False)),
        ([("cloud", -9), ("world", 1)], [("cloud", 9.4)], None, (False, True)),  # a crash too
        ([("cloud", -9)], [("cloud", 9.4)], "router died", (True, False)),  # given up
    ],
)
def test_the_supervisors_records_of_one_kill(deaths, restarts, failed, ok):
    from types import SimpleNamespace

    from deploy.faults import supervised

    sup = {
        "deaths": [{"t": 8.0, "role": r, "code": c} for r, c in deaths],
        "restarts": [{"t": t, "role": r, "pid": 1, "ready_s": 0.4} for r, t in restarts],
        "failed": failed,
    }
    rec = SimpleNamespace(extras={"supervision": sup})
    got = supervised.supervision_checks(rec, "cloud")  # type: ignore[arg-type]
    assert [c.name for c in got] == ["death_seen", "restarted"]
    assert tuple(c.ok for c in got) == ok
    t = supervised.ready_again_t(rec, "cloud")  # type: ignore[arg-type]
    assert t == restarts[0][1] if restarts else math.isnan(t)


@pytest.mark.parametrize(
    ("ready_after", "failed", "called"),
    [(3, None, True), (None, None, False), (None, "gone", False)],
)
def test_when_restarted_pumps_until_the_supervisor_found_it_ready(ready_after, failed, called):
    """The action pumps the fleet (the supervisor polls inside pump) until the role's restart is
    recorded, then runs its action; it gives up at its deadline or when the supervisor did."""
    from types import SimpleNamespace

    watch = SimpleNamespace(restarts=[], failed=failed, ready_timeout_s=0.0)
    pumps: list[float] = []

    def pump(duration: float) -> None:
        pumps.append(duration)
        if ready_after is not None and len(pumps) == ready_after:
            watch.restarts.append({"role": "cloud", "t": 9.0})

    cfg = SimpleNamespace(supervision=SimpleNamespace(backoff_s=0.01))
    fleet = SimpleNamespace(watch=watch, cfg=cfg, pump=pump)
    rec = SimpleNamespace(probe=SimpleNamespace(drain=lambda: None))
    seen: list[object] = []
    runner.when_restarted("cloud", lambda f, r: seen.append(f))(fleet, rec)
    assert seen == ([fleet] if called else [])
    if called:
        assert len(pumps) == ready_after
    elif failed:
        assert not pumps  # nothing pumped once the supervisor gave up
    else:
        assert pumps  # pumped until its deadline, then gave up

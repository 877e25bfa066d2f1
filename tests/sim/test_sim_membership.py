"""Agents leave and join the ring in the simulator (``Scenario.membership``): the live agents
re-form the regular polygon of N_live, rows of the old ring are refused, runs are
deterministic; ``circumnav sim membership`` writes its figure and summary."""

import json
import math
from dataclasses import replace

import pytest

from deploy.cli import main
from world.sim.membership import MembershipSettings, error_before, scenario, summarise
from world.sim.reference import simulate
from world.sim.scenario import Join, Leave, Scenario

DEFAULT = MembershipSettings()  # N = 5, agent 3 leaves at 60 s, back at 140 s, T = 240 s


@pytest.fixture(scope="module")
def default_run():
    res = simulate(scenario(DEFAULT), DEFAULT.seed, trace=True)
    return res, summarise(DEFAULT, res)


def test_the_four_re_form_a_square_and_then_the_five_a_pentagon(default_run):
    res, s = default_run
    before_join = s["spacing_error"]["before_join"]
    assert before_join["n_live"] == 4 and before_join["t"] > 130.0
    assert before_join["error_rad"] <= 0.02 * (2.0 * math.pi / 4)
    end = s["spacing_error"]["end"]
    assert end["n_live"] == 5 and end["error_rad"] <= 0.02 * (2.0 * math.pi / 5)
    assert res.record.winding == 1 and res.record.final_angle_error == end["error_rad"]
    assert res.ring.members == (1, 2, 3, 4, 5) and res.ring.version == 2
    assert DEFAULT.leave + DEFAULT.grace < s["reformed_at"]["after_leave"] < DEFAULT.join
    assert DEFAULT.join < s["reformed_at"]["after_join"] < DEFAULT.horizon


def test_the_agent_is_out_of_the_plane_and_the_ring_changes_after_the_grace(default_run):
    res, s = default_run
    tr = res.trace
    out = [t for t, p in zip(tr.t, tr.pos, strict=True) if math.isnan(p[2][0])]
    assert min(out) >= DEFAULT.leave and max(out) < DEFAULT.join
    four = [t for t, n in zip(tr.t, tr.n_live, strict=True) if n == 4]
    assert min(four) == DEFAULT.leave + DEFAULT.grace and max(four) < DEFAULT.join
    assert all(math.isnan(b[2]) for t, b in zip(tr.t, tr.beta, strict=True) if t in out)
    # rows of the old ring were refused, never paired with the new ring's constants
    assert s["counters"]["ring_mismatch"] > 0
    assert all(a.ring == res.ring for a in res.agents)
    assert len(res.retired) == 1 and res.retired[0].i == 3


def test_the_access_rate_stays_near_the_rate_before_the_leave(default_run):
    rate = default_run[1]["access_rate_hz"]
    assert rate["before_join"] == pytest.approx(4 / 5 * rate["before_leave"], rel=0.3)
    assert rate["end"] == pytest.approx(rate["before_leave"], rel=0.3)


def test_a_run_with_membership_is_deterministic(default_run):
    res, _ = default_run
    again = simulate(scenario(DEFAULT), DEFAULT.seed, trace=True)
    assert again.trace.access_log == res.trace.access_log
    assert again.final_positions == res.final_positions


def test_back_in_its_gap_at_another_time_the_five_re_form():
    st = replace(DEFAULT, join=150.0, horizon=250.0, join_position="gap")
    res = simulate(scenario(st), st.seed, trace=True)
    end = error_before(res.trace, st.horizon)
    assert res.record.winding == 1 and end["error_rel"] <= 0.02


def test_back_where_it_left_outside_its_gap_the_ring_winds_twice():
    st = replace(DEFAULT, join=150.0, horizon=250.0)
    res = simulate(scenario(st), st.seed)
    assert res.record.winding == 2 and res.record.winding_initial == 1


def test_back_within_the_grace_the_ring_never_changes():
    st = replace(DEFAULT, join=61.0, horizon=90.0)
    res = simulate(scenario(st), st.seed, trace=True)
    assert res.ring.version == 0 and set(res.trace.n_live) == {5}
    assert res.agents[2].counters.ring_changes == 0 and res.agents[2].ring.version == 0


def test_bad_membership_events_are_refused():
    scn = scenario(DEFAULT)
    bad = {
        "has not left": (Join(10.0, 3),),
        "has left already": (Leave(10.0, 3), Leave(20.0, 3)),
        "time order": (Leave(20.0, 3), Join(10.0, 3)),
        "1..5": (Leave(10.0, 6),),
        "at least 2": (Leave(1.0, 1), Leave(2.0, 2), Leave(3.0, 3), Leave(4.0, 4)),
        "coincides": (Leave(1.0, 1), Join(2.0, 1, (0.0, 0.0))),
        "'gap'": (Leave(1.0, 1), Join(2.0, 1, "middle")),
    }
    for what, events in bad.items():
        with pytest.raises(ValueError, match=what):
            Scenario(scn.params, scn.target, scn.initial, membership=events)
    with pytest.raises(ValueError, match="grace"):
        Scenario(scn.params, scn.target, scn.initial, grace=-1.0)


def test_the_command_writes_the_figure_and_the_summary(tmp_path, capsys):
    argv = ["sim", "membership", "--out", str(tmp_path), "--leave", "20", "--join", "45"]
    assert main([*argv, "--horizon", "60", "--join-position", "gap"]) == 0
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["settings"]["join_position"] == "gap" and s["ring_end"]["version"] == 2
    assert set(s["spacing_error"]) == {"before_leave", "before_join", "end"}
    assert (tmp_path / "membership.png").read_bytes()[:4] == b"\x89PNG"
    printed = capsys.readouterr().out
    assert "before_leave" in printed and "before_join" in printed and "end" in printed


def test_the_command_names_a_bad_option(tmp_path):
    with pytest.raises(SystemExit, match="join-position"):
        main(["sim", "membership", "--out", str(tmp_path), "--join-position", "here"])
    with pytest.raises(SystemExit, match="agent = 7"):
        main(["sim", "membership", "--out", str(tmp_path), "--agent", "7"])

"""The user-facing commands: `circumnav sim paper`, `sim run`, their outputs and errors."""

import json
import subprocess
import sys

import pytest

from deploy.cli import main

# Section VII-A's scenario (the paper's law on the circle): `sim run` defaults to the fleet's
VII_A = [
    "--kappa",
    "1",
    "--alpha",
    "0.5",
    "--mode",
    "circle",
    "--min-separation",
    "0",
    "--fresh-bearing",
    "off",
    "--horizon",
    "25",
]


def test_sim_paper_writes_summary_records_and_figures(tmp_path, capsys):
    assert main(["sim", "paper", "--runs", "8", "--out", str(tmp_path), "--no-progress"]) == 0
    s = json.loads((tmp_path / "summary.json").read_text())
    for rule in ("A", "B"):
        for key in ("t_c", "accesses_before", "freq_total_hz", "freq_after_hz"):
            assert set(s[rule][key]) >= {"mean", "std", "n"}
            assert s[rule][key]["n"] == 8
        assert s["paper"][rule]["t_c"] > 0
    assert s["settings"]["runs"] == 8
    rows = (tmp_path / "runs.csv").read_text().splitlines()
    assert len(rows) == 1 + 16 and rows[0].startswith("seed,rule")
    for fig in ("fig2_beta_rule_a.png", "fig3_beta_rule_b.png", "fig4_planar_rule_b.png"):
        assert (tmp_path / fig).read_bytes()[:4] == b"\x89PNG"
    out = capsys.readouterr().out
    assert "Section VII-A" in out and "paper" in out and "Section VII-B" in out


def test_sim_run_from_flags_and_toml(tmp_path, capsys):
    assert main(["sim", "run", *VII_A, "--rule", "A", "--seed", "3", "--horizon", "10"]) == 0
    assert "converged: t_c" in capsys.readouterr().out
    cfg = tmp_path / "s.toml"
    cfg.write_text('[fleet]\nrule = "B"\n\n[sim]\nmode = "planar"\nhorizon_s = 150.0\n')
    assert main(["sim", "run", str(cfg), "--out", str(tmp_path / "o")]) == 0
    rec = json.loads((tmp_path / "o" / "record.json").read_text())
    assert rec["converged"] and rec["rule"] == "B"


def test_sim_run_says_when_the_ring_wound_up_off_the_circle(capsys):
    # N = 6 from seed 1 off the circle, the paper's VII-B gains and the separation guard of the
    # deployments: in the transient an agent passes its neighbour (β̂ compares bearings about
    # different, still wrong target estimates), the ring's winding goes 1 -> 2, and consensus
    # then drives agents 1 and 4 onto one point.  The report must say so, not just "not
    # converged" (docs/REPRODUCTION.md, "Off the circle the ring can wind").
    argv = [
        "sim",
        "run",
        "--n",
        "6",
        "--kappa",
        "0.2",
        "--alpha",
        "0.4",
        "--mode",
        "planar",
        "--seed",
        "1",
        "--r-min",
        "1.5",
        "--r-max",
        "3",
        "--horizon",
        "200",
        "--min-separation",
        "0.15",
        "--fresh-bearing",
        "off",
    ]
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert "final winding m=2 (initially 1)" in out and "vehicles share positions" in out
    line = next(x for x in out.splitlines() if "closest two vehicles" in x)
    assert line.split()[-3] == "0.000"  # "... 1 and 4, 0.000 m apart"


def test_a_bearing_measured_at_every_access_keeps_that_ring_in_order(capsys):
    argv = [
        "sim",
        "run",
        "--n",
        "6",
        "--kappa",
        "0.2",
        "--alpha",
        "0.4",
        "--mode",
        "planar",
        "--seed",
        "1",
        "--r-min",
        "1.5",
        "--r-max",
        "3",
        "--horizon",
        "200",
        "--min-separation",
        "0.15",
        "--fresh-bearing",
    ]
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert "order changed" not in out and "converged: t_c" in out
    line = next(x for x in out.splitlines() if "closest two vehicles" in x)
    assert float(line.split()[-3]) == pytest.approx(1.0, abs=0.01)  # the hexagon's side, D*


def test_sim_run_reports_the_closest_pair_of_a_formation_that_kept_its_order(capsys):
    assert main(["sim", "run", *VII_A, "--seed", "3"]) == 0  # N = 5: 2 sin(π/5) apart
    out = capsys.readouterr().out
    assert "order changed" not in out
    line = next(x for x in out.splitlines() if "closest two vehicles" in x)
    assert float(line.split()[-3]) == pytest.approx(2 * 0.5878, abs=0.01)


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--kappa", "-1"], "fleet.kappa = -1.0: expected a number > 0"),
        (["--n", "1"], "fleet.n = 1: expected an integer >= 2"),
        (["--d-star", "0"], "fleet.d_star = 0.0: expected a number > 0"),
        (["--target", "1;2"], "--target = '1;2': expected 'x,y'"),
        (["--horizon", "0"], "sim.horizon_s = 0.0: expected a number > 0"),
        (["--set", "sim.t0=now"], 'sim.t0 = "now": expected one of "snapshot", "sequential"'),
        (["--rule", "C", "--lookahead", "-1"], "fleet.rule_c.lookahead = -1.0: expected"),
    ],
)
def test_sim_run_bad_input_names_key_value_and_expectation(argv, message):
    p = subprocess.run(
        [sys.executable, "-m", "deploy.cli", "sim", "run", *argv], capture_output=True, text=True
    )
    assert p.returncode != 0
    assert message in p.stderr


def test_unknown_toml_key_is_named(tmp_path):
    cfg = tmp_path / "bad.toml"
    cfg.write_text("[sim]\nhorizon = 25.0\n")  # the key is horizon_s
    p = subprocess.run(
        [sys.executable, "-m", "deploy.cli", "sim", "run", str(cfg)], capture_output=True, text=True
    )
    assert p.returncode == 2 and "sim.horizon = 25.0: expected a key known in sim" in p.stderr


def _t_c_and_accesses(out: str) -> tuple[float, int]:
    t_c = float(next(x for x in out.splitlines() if "t_c =" in x).split("=")[1].split()[0])
    acc = int(next(x for x in out.splitlines() if "accesses before" in x).split()[3].rstrip(","))
    return t_c, acc


def test_sim_run_lookahead_selects_rule_cs_held_value(capsys):
    """--lookahead 0 is Rule C holding β̂ as (8a) does; the default (C0) converges sooner with
    fewer accesses (docs/RULES.md §5: 6.0 s and 73 against 7.8 s and 100 on 100 seeds)."""
    assert main(["sim", "run", *VII_A, "--rule", "C", "--seed", "3"]) == 0
    ahead = _t_c_and_accesses(capsys.readouterr().out)
    assert main(["sim", "run", *VII_A, "--rule", "C", "--seed", "3", "--lookahead", "0"]) == 0
    plain = _t_c_and_accesses(capsys.readouterr().out)
    assert ahead[0] < 0.9 * plain[0] and ahead[1] < 0.9 * plain[1]


def test_sim_compare_rejects_a_negative_lookahead():
    p = subprocess.run(
        [sys.executable, "-m", "deploy.cli", "sim", "compare", "--lookahead", "-0.5"],
        capture_output=True,
        text=True,
    )
    assert p.returncode != 0 and "--lookahead = -0.5: expected a number >= 0" in p.stderr


def test_a_closed_pipe_is_not_an_error():
    p = subprocess.run(
        f"{sys.executable} -m deploy.cli sim run --seed 3 | head -c 10",
        shell=True,
        capture_output=True,
        text=True,
    )
    assert p.returncode == 0 and "Traceback" not in p.stderr and "BrokenPipe" not in p.stderr


def test_bench_fresh_install_is_the_packages_without_bytecode(tmp_path):
    # `bench sim` times a fresh install on such a copy: Python compiles every module, numba
    # the kernel (its object would sit in the copy's __pycache__)
    from world.sim.bench import PACKAGES, ROOT, fresh_copy

    dest = fresh_copy(ROOT, tmp_path / "copy")
    assert sorted(p.name for p in dest.iterdir()) == sorted(PACKAGES)
    assert (dest / "world" / "sim" / "kernel.py").read_bytes() == (
        ROOT / "world" / "sim" / "kernel.py"
    ).read_bytes()
    assert not list(dest.rglob("__pycache__"))
    with pytest.raises(ValueError, match="no package folder 'agent'"):
        fresh_copy(dest / "world", tmp_path / "other")

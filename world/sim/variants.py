"""``circumnav sim variants``: how Rule A's table moves with the constants the paper leaves
open (its initial-condition distribution and the norms in (25) are not printed)."""

import math

import numpy as np

from agent.core.params import ControlParams
from world.sim.experiment import fast_args, initial_angles
from world.sim.fast import RULE_A, run_many
from world.sim.paper import PAPER_VII_A

BASE = ControlParams(n=5, kappa=1.0, alpha=0.5, rule="A")


def variants() -> list[tuple[str, np.ndarray, np.ndarray]]:
    ka, g = fast_args(BASE)

    def with_(k: int, value: float) -> np.ndarray:
        out = ka.copy()
        out[k] = value
        return out

    return [  # ka = (κ, a, b, ς_0, η_0, δ, c)
        ("as printed (default)", ka, g),
        ("‖ς(τ)‖ read as ς_i(τ) (no √N)", with_(6, ka[6] / math.sqrt(5)), g),
        ("‖B_T‖ = 1", with_(6, BASE.rule_a.sigma0 * math.sqrt(5)), g),
        ("δ = 1 (normal L_r)", with_(5, 1.0), g),
        ("γ_i = 1 for all i", ka, np.ones(5)),
    ]


def main() -> None:
    th = np.array([initial_angles(s, 5) for s in range(100)])
    p = PAPER_VII_A["A"]
    print(
        f"{'Rule A variant':36s} {'t_c':>6s} {'acc.before':>10s} {'f_total':>8s} {'f_after':>8s}\n"
        f"{'paper':36s} {p['t_c']:6.2f} {p['accesses_before']:10.0f} "
        f"{p['freq_total_hz']:8.1f} {p['freq_after_hz']:8.1f}"
    )
    om0 = np.full(th.shape, BASE.kappa * BASE.alpha)
    for name, ka, g in variants():
        st = run_many(th, om0, 1.0, 0.5, RULE_A, 25.0, BASE.min_dwell, False, ka, g)
        tc, bef, aft = st[:, 0], st[:, 1], st[:, 2]
        print(
            f"{name:36s} {np.mean(tc):6.2f} {np.mean(bef):10.0f} {np.mean(bef / tc):8.1f} "
            f"{np.mean(aft / (25.0 - tc)):8.1f}"
        )

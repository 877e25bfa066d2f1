"""Graph quantities of the directed ring, eqs. (1)-(3) and (27), computed, not typed in.

Agent i downloads the row of agent j = i % N + 1: the edges are {(i % N + 1, i)}.  The
spanning tree takes (2, 1), (3, 2), ..., (N, N-1) and leaves the cotree edge (1, N).  On a
live ring (:mod:`agent.core.membership`) N is N_live and the vertices are the members' places.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np


def ring_edges(n: int) -> list[tuple[int, int]]:
    """Edges (j, i), 1-based, tree edges first: (i+1, i) for i = 1..N-1, then (1, N)."""
    if n < 2:
        raise ValueError(f"n = {n}: expected a ring of at least 2 agents")
    return [(i + 1, i) for i in range(1, n)] + [(1, n)]


def laplacian(n: int, edges: list[tuple[int, int]]) -> np.ndarray:
    """Eq. (1): L_ij = -1 if (j, i) ∈ E, L_ii = -Σ_k≠i L_ik."""
    lap = np.zeros((n, n))
    for j, i in edges:
        lap[i - 1, j - 1] = -1.0
    lap[np.diag_indices(n)] = -lap.sum(axis=1)
    return lap


def incidence(n: int, edges: list[tuple[int, int]]) -> np.ndarray:
    """Eq. (2): B_ik = 1 if e_k = (j, i) (i is the head), -1 if e_k = (i, j), 0 otherwise."""
    b = np.zeros((n, len(edges)))
    for k, (tail, head) in enumerate(edges):
        b[head - 1, k] = 1.0
        b[tail - 1, k] = -1.0
    return b


@dataclass(frozen=True, slots=True)
class RingConstants:
    """Constants of Rule A for the directed ring of ``n`` agents with gain κ.

    Attributes:
        lam: λ = min real eig(L_r).
        delta: δ = ‖V‖‖V⁻¹‖ (2-norms), V the eigenvectors of L_r.
        gamma: γ_i of eq. (27), i = 1..N (index 0 is agent 1).
        norm_bt: ‖B_T‖ (2-norm), used in eq. (25).
    """

    lam: float
    delta: float
    gamma: tuple[float, ...]
    norm_bt: float


def reduced_edge_laplacian(n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Eq. (3) for the ring: returns (L_r, B_T, M) with M = B_T° + B_C° (B_T† B_C)^T."""
    edges = ring_edges(n)
    b = incidence(n, edges)
    bo = np.where(b > 0.0, b, 0.0)  # B°: B with its negative entries replaced by zero
    b_t, b_c = b[:, : n - 1], b[:, n - 1 :]
    bo_t, bo_c = bo[:, : n - 1], bo[:, n - 1 :]
    b_t_pinv = np.linalg.pinv(b_t)  # left pseudo-inverse: B_T has full column rank
    m = bo_t + bo_c @ (b_t_pinv @ b_c).T
    return b_t.T @ m, b_t, m


@lru_cache(maxsize=64)
def ring_constants(n: int, kappa: float = 1.0) -> RingConstants:
    """λ, δ, γ and ‖B_T‖ for the directed ring; γ_i = κ‖row i of M‖ (eq. (27))."""
    l_r, b_t, m = reduced_edge_laplacian(n)
    eigvals, v = np.linalg.eig(l_r)
    lam = float(np.min(eigvals.real))
    delta = float(np.linalg.norm(v, 2) * np.linalg.norm(np.linalg.inv(v), 2))
    gamma = tuple(float(kappa * np.linalg.norm(m[i])) for i in range(n))
    return RingConstants(lam, delta, gamma, float(np.linalg.norm(b_t, 2)))

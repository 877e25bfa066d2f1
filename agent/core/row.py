"""The cloud row of Table I: what one agent leaves in the repository at each access.

Symbol map (paper -> code): tau_{i,k} -> ``tau``, phi_hat_i(tau_{i,k}) -> ``phi_hat``,
omega_i(tau_{i,k}) -> ``omega``, tau_{i,k+1} -> ``tau_next``.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True, slots=True)
class CloudRow:
    """One row of Table I, written by agent ``agent`` at its access time ``tau``.

    Attributes:
        agent: index i of the writer, 1-based as in the paper.
        tau: time of the access that wrote the row [s].
        phi_hat: estimated bearing of the target at ``tau``, unit vector (world frame).
        omega: angular speed applied from ``tau`` on [rad/s], eq. (8a).
        tau_next: scheduled time of the writer's next access [s].
        ring: version of the ring membership the row was written under
            (:class:`agent.core.membership.Ring`; 0: the paper's fixed ring of N).
    """

    agent: int
    tau: float
    phi_hat: tuple[float, float]
    omega: float
    tau_next: float
    ring: int = 0

"""The paper's cloud-access rules A (21)-(27) and B (28), and the factory that picks a rule
(A, B or Rule C of :mod:`agent.core.rule_c`) by ``params.rule``.

A rule is built for one ring (:class:`agent.core.membership.Ring`, default the full ring of
``params.n``): its constants are those of the ring's N_live agents, and Rule A's γ (27) is
indexed by the neighbour's place on that ring, not by its id.  A new ring means a new rule.
"""

from __future__ import annotations

from agent.core import rule_a
from agent.core.access import AccessContext, AccessRule, HoldsBetaHat
from agent.core.membership import Ring, full_ring
from agent.core.params import ControlParams
from agent.core.rule_c import RuleC


class RuleA(HoldsBetaHat):
    """Eqs. (21)-(27): access when the bound σ_{i,k}(t) reaches the threshold ς_i(t)."""

    name = "A"

    def __init__(self, params: ControlParams, ring: Ring) -> None:
        self.k = rule_a.RuleAConstants.from_params(params, ring.n)
        self._place = {a: k + 1 for k, a in enumerate(ring.members)}  # id -> place on the ring

    def next_access(self, ctx: AccessContext) -> float:
        j = self._place[ctx.j]  # μ_j of (22), (24): γ of j's place on the ring (27)
        return rule_a.next_access(self.k, j, ctx.tau, ctx.omega, ctx.row.omega, ctx.row.tau_next)


class RuleB(HoldsBetaHat):
    """Eq. (28): access after sweeping β̂_{i,k} at ω_{i,k}: τ_{i,k+1} = τ_{i,k} + β̂_{i,k}/ω_{i,k}."""

    name = "B"

    def next_access(self, ctx: AccessContext) -> float:
        return ctx.tau + ctx.beta_hat / ctx.omega


def make_rule(params: ControlParams, ring: Ring | None = None) -> AccessRule:
    """The rule object for one agent on ``ring`` (default: all ``params.n`` agents), chosen by
    ``params.rule``; the ring needs at least 2 members."""
    ring = full_ring(params.n) if ring is None else ring
    if ring.n < 2:
        raise ValueError(f"ring.members = {ring.members}: a rule needs a ring of at least 2")
    if params.rule == "A":
        return RuleA(params, ring)
    if params.rule == "B":
        return RuleB()
    return RuleC(params, ring.n)

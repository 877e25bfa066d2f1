"""The paper's cloud-access rules A (21)-(27) and B (28), and the factory that picks a rule
(A, B or Rule C of :mod:`agent.core.rule_c`) by ``params.rule``."""

from __future__ import annotations

from agent.core import rule_a
from agent.core.access import AccessContext, AccessRule, HoldsBetaHat
from agent.core.params import ControlParams
from agent.core.rule_c import RuleC


class RuleA(HoldsBetaHat):
    """Eqs. (21)-(27): access when the bound σ_{i,k}(t) reaches the threshold ς_i(t)."""

    name = "A"

    def __init__(self, params: ControlParams) -> None:
        self.k = rule_a.RuleAConstants.from_params(params)

    def next_access(self, ctx: AccessContext) -> float:
        return rule_a.next_access(
            self.k, ctx.j, ctx.tau, ctx.omega, ctx.row.omega, ctx.row.tau_next
        )


class RuleB(HoldsBetaHat):
    """Eq. (28): access after sweeping β̂_{i,k} at ω_{i,k}: τ_{i,k+1} = τ_{i,k} + β̂_{i,k}/ω_{i,k}."""

    name = "B"

    def next_access(self, ctx: AccessContext) -> float:
        return ctx.tau + ctx.beta_hat / ctx.omega


def make_rule(params: ControlParams) -> AccessRule:
    """The rule object for one agent, chosen by ``params.rule``."""
    if params.rule == "A":
        return RuleA(params)
    if params.rule == "B":
        return RuleB()
    return RuleC(params)

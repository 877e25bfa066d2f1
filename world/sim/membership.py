"""``circumnav sim membership``: an agent leaves the ring and comes back (docs/MEMBERSHIP.md);
the spacing error max_i |β_i - 2πm/N_live| before the leave, before the join and at the end."""

import itertools
import json
import math
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np

from agent.core.geometry import Vec
from agent.core.params import ControlParams, RuleName
from deploy.base.starts import off_circle_positions
from world.sim.figures import new_figure
from world.sim.metrics import spacing_error
from world.sim.reference import ReferenceResult, Trace, simulate
from world.sim.scenario import Join, Leave, MembershipEvent, Scenario

TARGET = (0.0, 0.0)
REFORMED_TOL = 0.02  # "re-formed": every β_i within 2 % of 2πm/N_live


@dataclass(frozen=True, slots=True)
class MembershipSettings:
    """The scenario: ``agent`` leaves at ``leave`` [s] and joins at ``join`` [s] (``None``:
    never) at ``join_position`` (a point [m], ``None``: where it left, ``"gap"``: mid-gap on
    the circle, :class:`world.sim.scenario.Join`)."""

    n: int = 5
    agent: int = 3
    leave: float = 60.0
    join: float | None = 140.0
    horizon: float = 240.0
    grace: float = 3.0
    join_position: Vec | Literal["gap"] | None = None
    rule: RuleName = "B"
    kappa: float = 0.2
    alpha: float = 0.4
    seed: int = 1
    r_min: float = 1.5
    r_max: float = 3.0

    def __post_init__(self) -> None:
        if not 1 <= self.agent <= self.n:
            raise ValueError(f"agent = {self.agent!r}: expected 1..n = {self.n}")
        if not 0.0 < self.leave < self.horizon:
            raise ValueError(f"leave = {self.leave!r}: expected 0 < leave < horizon")
        if self.join is not None and not self.leave < self.join <= self.horizon:
            raise ValueError(f"join = {self.join!r}: expected leave < join <= horizon")


def scenario(st: MembershipSettings) -> Scenario:
    p = ControlParams(n=st.n, d_star=1.0, kappa=st.kappa, alpha=st.alpha, rule=st.rule)
    rng = np.random.default_rng(st.seed)
    initial = off_circle_positions(rng, TARGET, st.n, st.r_min, st.r_max)
    events: tuple[MembershipEvent, ...] = (Leave(st.leave, st.agent),)
    if st.join is not None:
        events += (Join(st.join, st.agent, st.join_position),)
    return Scenario(p, TARGET, initial, st.horizon, membership=events, grace=st.grace)


def error_before(trace: Trace, t: float) -> dict[str, float]:
    """The spacing error at the last sample before ``t`` (at ``t`` itself if it is the last)."""
    last = trace.t[-1] <= t
    k = len(trace.t) - 1 if last else max(0, int(np.searchsorted(trace.t, t, side="left")) - 1)
    err, rel = spacing_error(trace.beta[k])
    return {"t": trace.t[k], "error_rad": err, "error_rel": rel, "n_live": trace.n_live[k]}


def reformed_at(trace: Trace, t0: float, t1: float, tol: float = REFORMED_TOL) -> float:
    """The first sample time in [t0, t1) from which the spacing error stays within ``tol``
    (relative) up to t1; NaN if the last sample before t1 is not within ``tol``."""
    since = math.nan
    for t, betas in zip(trace.t, trace.beta, strict=True):
        if t < t0 or t >= t1:
            continue
        within = spacing_error(betas)[1] <= tol
        if not within or math.isnan(since):
            since = t if within else math.nan
    return since


def access_rate(trace: Trace, t0: float, t1: float) -> float:
    """The fleet's cloud accesses per second in [t0, t1)."""
    return sum(1 for t, _ in trace.accesses if t0 <= t < t1) / (t1 - t0)


def summarise(st: MembershipSettings, res: ReferenceResult) -> dict[str, Any]:
    tr = res.trace
    assert tr is not None
    ring_change = st.leave + st.grace
    # the last 30 s before the leave, the join and T; the spacing error is taken at each end
    windows = {"before_leave": (max(0.0, st.leave - 30.0), st.leave)}
    reformed = {"after_leave": reformed_at(tr, ring_change, st.join or math.inf)}
    if st.join is not None:
        windows["before_join"] = (max(ring_change, st.join - 30.0), st.join)
        reformed["after_join"] = reformed_at(tr, st.join, math.inf)
    windows["end"] = (max(st.join or ring_change, st.horizon - 30.0), st.horizon)
    cores = res.agents + res.retired
    counters = {
        k: sum(getattr(a.counters, k) for a in cores)
        for k in ("accesses", "measurements", "ring_mismatch", "ring_changes", "no_row")
    }
    return {
        "settings": asdict(st),
        "spacing_error": {name: error_before(tr, t) for name, (_, t) in windows.items()},
        "reformed_at": reformed,
        "reformed_tol": REFORMED_TOL,
        "access_rate_hz": {k: access_rate(tr, *w) for k, w in windows.items()},
        "access_windows": windows,
        "counters": counters,
        "ring_end": {"version": res.ring.version, "members": list(res.ring.members)},
        "record": res.record.as_dict(),
    }


def plot(st: MembershipSettings, trace: Trace, path: Path) -> None:
    """Trajectories (left) and β_i - 2π/N_live against time (right), the leave, the ring
    change and the join marked."""
    margins = {"left": 0.06, "right": 0.99, "bottom": 0.12, "top": 0.88, "wspace": 0.18}
    fig, (ax_xy, ax_b) = new_figure((12, 4.6), 2, {"width_ratios": [1, 1.9]}, **margins)
    for i in range(st.n):
        colour = f"C{i}"
        xs, ys = [p[i][0] for p in trace.pos], [p[i][1] for p in trace.pos]
        ax_xy.plot(xs, ys, lw=0.5, color=colour, label=f"agent {i + 1}")
        ax_xy.plot(xs[0], ys[0], "o", ms=4, color=colour)
        spacing = [b[i] - 2.0 * math.pi / n for b, n in zip(trace.beta, trace.n_live, strict=True)]
        ax_b.plot(trace.t, spacing, lw=0.9, color=colour, label=f"β{i + 1}")
    _mark_agent(ax_xy, st, trace)
    ax_xy.plot(*TARGET, "k*", ms=10)
    title = "trajectories (o: start, x: left, s: joined)"
    ax_xy.set(aspect="equal", title=title, xlabel="x [m]", ylabel="y [m]")
    ax_xy.legend(fontsize=7, loc="upper right")
    events = [(st.leave, "leave"), (st.leave + st.grace, "ring")]
    for k, (t, what) in enumerate(events + ([(st.join, "join")] if st.join is not None else [])):
        ax_b.axvline(t, color="0.4", ls=":", lw=1)
        y = 1.01 + 0.04 * (k % 2)
        ax_b.text(t, y, what, transform=ax_b.get_xaxis_transform(), fontsize=7, ha="center")
    ax_b.axhline(0.0, color="k", ls="--", lw=0.8)
    ax_b.set(xlabel="t [s]", ylabel="β_i - 2π/N_live [rad]", ylim=(-1.5, 2.5))
    ax_b.legend(ncol=st.n, fontsize=7, loc="upper right")
    fig.suptitle(
        f"agent {st.agent} leaves at {st.leave:g} s, the ring drops it at "
        f"{st.leave + st.grace:g} s" + (f", it joins at {st.join:g} s" if st.join else "")
    )
    fig.savefig(path, dpi=120)


def _mark_agent(ax: Any, st: MembershipSettings, trace: Trace) -> None:
    """An x where the leaving agent left the plane, a square where it came back."""
    k, colour = st.agent - 1, f"C{st.agent - 1}"
    xy = [p[k] for p in trace.pos]
    for a, b in itertools.pairwise(xy):
        if math.isnan(b[0]) != math.isnan(a[0]):
            y, marker = (a, "x") if math.isnan(b[0]) else (b, "s")
            ax.plot(*y, marker, ms=8, mew=2, color=colour, mfc="none")


def report(summary: dict[str, Any]) -> str:
    lines = [f"{'when':14s} {'t [s]':>8s} {'N_live':>6s} {'error [rad]':>12s} {'relative':>9s}"]
    for name, e in summary["spacing_error"].items():
        lines.append(
            f"{name:14s} {e['t']:8.2f} {e['n_live']:6d} {e['error_rad']:12.4f} "
            f"{100.0 * e['error_rel']:8.2f}%"
        )
    tol = 100.0 * summary["reformed_tol"]
    for name, t in summary["reformed_at"].items():
        lines.append(f"re-formed {name} (within {tol:g} %): t = {t:.2f} s")
    rates = ", ".join(f"{k} {v:.2f}" for k, v in summary["access_rate_hz"].items())
    lines.append(f"fleet access rate [Hz], last 30 s: {rates}")
    return "\n".join(lines)


def _position(text: str | None) -> Vec | Literal["gap"] | None:
    """``--join-position``: None (where it left), ``gap``, or ``X,Y`` [m]."""
    if text is None or text == "gap":
        return text
    x, _, y = text.partition(",")
    try:
        return (float(x), float(y))
    except ValueError:
        raise SystemExit(
            f"error: --join-position = {text!r}: expected X,Y in metres or 'gap'"
        ) from None


def main(args: Any) -> int:
    """The command: settings from ``args`` (see deploy/cli.py), the run, its figure, summary
    and report."""
    given = {
        k: getattr(args, k) for k in ("n", "agent", "leave", "horizon", "grace", "rule", "seed")
    }
    join = None if args.join < 0 else args.join
    try:
        st = MembershipSettings(**given, join=join, join_position=_position(args.join_position))
        scn = scenario(st)  # with the scenario's own checks (grace, positions)
    except ValueError as e:
        raise SystemExit(f"error: {e}") from None
    res = simulate(scn, st.seed, trace=True)
    summary = summarise(st, res)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    assert res.trace is not None
    plot(st, res.trace, out / "membership.png")
    (out / "summary.json").write_text(json.dumps(summary, indent=2, allow_nan=True) + "\n")
    print(report(summary))
    print(f"\nwrote {out}/membership.png and {out}/summary.json")
    return 0

"""Scenarios of the cloud link, the cloud process and the agent processes."""

from __future__ import annotations

import functools
import itertools
import math
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

from agent.core.geometry import TWO_PI
from agent.core.row import CloudRow
from deploy.faults.analysis import angular_rate, fmt, recovery_time, speeds, window_errors
from deploy.faults.checks import acked_by_agent, converge_time, finish, link_totals, timeouts
from deploy.faults.netns import NetnsFleet, netns_capability, set_link, veth_namespace
from deploy.faults.rerun import made_again_if_starved, until_judged
from deploy.faults.results import Check, FaultResult
from deploy.faults.runner import (
    Action,
    RunRecord,
    cloud_db,
    fault_config,
    read_rows,
    run_fleet,
    when_restarted,
)
from deploy.faults.settings import FAULT_T, RECOVERY_MISSION_S, TOL
from deploy.faults.supervised import fly_killed, restart_checks
from deploy.faults.virtual import run_virtual
from deploy.launch.up import Fleet

VICTIM, FOLLOWER = 3, 2  # of the agent scenarios: agent 2's neighbour is 3 (j = i mod N + 1)


def run_baseline(seed: int, out: Path) -> RunRecord:
    """The fleet without a fault, flown as processes (made again if starved)."""
    base, _, note = until_judged(
        lambda o: run_fleet("baseline", fault_config(seed), o), baseline_row, out
    )
    base.extras["reran"] = note
    return base


def run_virtual_baseline(seed: int, out: Path) -> RunRecord:
    """The fleet without a fault on the virtual clock."""
    return run_virtual("baseline_virtual", fault_config(seed), out)


def baseline_row(base: RunRecord) -> FaultResult:
    formed = f"formed (10 %) from t = {fmt(converge_time(base), '.1f')} s"
    notes = [formed, f"{base.accesses()} accesses", f"{timeouts(base)} timeouts"]
    return finish("baseline", "no fault", base, None, [], notes)


def longest_blind(rec: RunRecord) -> tuple[int, float, float]:
    """(agent, start [s], length [s]) of the longest stretch between two successive accesses
    of one agent ((0, NaN, 0) if no agent accessed twice)."""
    best = (0, math.nan, 0.0)
    for i in range(1, rec.n + 1):
        ts = sorted(rec.observer.accesses.get(i, []))
        for a, b in itertools.pairwise(ts):
            if b - a > best[2]:
                best = (i, a, b - a)
    return best


CLOUD_LOSS = {"loss_p": "0.2", "delay_s": "0.05", "jitter": '"uniform"', "jitter_scale_s": "0.02"}
CLOUD_BURST = {"p_good_to_bad": "0.05", "p_bad_to_good": "0.25", "loss_in_good": "0.0"}
CLOUD_BURST.update(loss_in_bad="1.0", delay_s="0.05", jitter='"uniform"', jitter_scale_s="0.02")


def cloud_link(link: Mapping[str, str]) -> dict[str, str]:
    """Overrides that put ``link`` on every agent's cloud link."""
    return {f"links.cloud.{k}": v for k, v in link.items()}


def _cloud_loss(
    name: str, seed: int, out: Path, base: RunRecord, link: Mapping[str, str], text: str, **kw: Any
) -> FaultResult:
    rec = run_virtual(name, fault_config(seed, cloud_link(link)), out, **kw)
    tot = link_totals(rec, "cloud")
    dropped = tot.get("dropped_loss", 0) + tot.get("dropped_burst", 0)
    sent = tot.get("sent", 0)
    detail = f"link model dropped {dropped:.0f} of {sent:.0f} messages "
    detail += f"({dropped / max(sent, 1):.1%}); {timeouts(rec)} timeouts"
    checks = [Check("drops_counted", dropped > 0 and timeouts(rec) > 0, detail)]
    who, since, blind = longest_blind(rec)
    notes = [
        f"dropped {dropped / max(sent, 1):.0%} of {sent:.0f} msgs",
        f"{timeouts(rec)} timeouts",
        f"longest blind spell agent {who}, {blind:.1f} s from t = {fmt(since, '.1f')} s",
        f"formed (10 %) from t = {fmt(converge_time(rec), '.1f')} s "
        f"(baseline {fmt(converge_time(base), '.1f')})",
    ]
    return finish(name, text, rec, base, checks, notes)


def cloud_loss(seed: int, out: Path, base: RunRecord) -> FaultResult:
    """Agent<->cloud: 20 % independent loss, 50 ± 20 ms delay (uniform), both legs."""
    text = "links.cloud loss_p=0.2, delay 50±20 ms (uniform)"
    return _cloud_loss("cloud_loss", seed, out, base, CLOUD_LOSS, text)


def cloud_burst(seed: int, out: Path, base: RunRecord) -> FaultResult:
    """Agent<->cloud: Gilbert–Elliott bursts (mean burst of 4 messages, 17 % loss on average),
    50 ± 20 ms delay; RECOVERY_MISSION_S long, to judge the fleet re-formed after a long burst."""
    text = "links.cloud Gilbert-Elliott g->b 0.05, b->g 0.25, loss 0/1, 50±20 ms, "
    text += f"{RECOVERY_MISSION_S:.0f} s"
    return _cloud_loss(
        "cloud_burst", seed, out, base, CLOUD_BURST, text, mission_s=RECOVERY_MISSION_S
    )


def _collect_rows(key: str) -> Callable[[Fleet, RunRecord], None]:
    def do(fleet: Fleet, rec: RunRecord) -> None:
        from deploy.launch.status import collect

        rows = collect(fleet.cfg, timeout=1.0, secrets=fleet.secrets)["rows"]
        rec.extras[key] = {i: r for i, r in rows.items() if isinstance(r, CloudRow)}

    return do


def ride_out(rec: RunRecord, agent: int, t0: float, t1: float) -> tuple[float, float]:
    """(measured angular speed over [t0, t1], the agent's last ω announced before t0)."""
    rate = angular_rate(rec.observer.poses.get(agent, []), rec.target, t0, t1)
    d = rec.offsets.get(agent, 0.0)
    last = [a.omega for a in rec.probe.accesses.get(agent, []) if a.t < t0 + d]
    return rate, (last[-1] if last else math.nan)


def ride_out_check(rec: RunRecord, agents: Sequence[int], t0: float, t1: float) -> Check:
    worst = 0.0
    parts = []
    for i in agents:
        rate, omega = ride_out(rec, i, t0, t1)
        err = abs(rate - omega) / omega if math.isfinite(rate) and omega > 0 else math.inf
        worst = max(worst, err)
        parts.append(f"{i}: {rate:.3f} vs {omega:.3f}")
    detail = f"angular speed over [{t0:.1f}, {t1:.1f}] s vs last omega (rad/s) "
    return Check(
        "ride_out", worst <= 0.05, detail + f"{', '.join(parts)}; worst {worst:.1%} (tolerance 5 %)"
    )


def rows_survive_check(rec: RunRecord, kill_t: float) -> Check:
    """Every row the cloud acknowledged before ``kill_t`` (or served 0.5 s before it) is in its
    SQLite file after the kill (``extras["disk"]``) and served once it is back
    (``extras["post"]``)."""
    pre, disk, post = (rec.extras.get(k, {}) for k in ("pre", "disk", "post"))
    acked = acked_by_agent(rec)
    missing = []
    for i in range(1, rec.n + 1):
        before = [tau for tau, by in acked[i] if by <= kill_t]
        need = max([*before, pre[i].tau if i in pre else -math.inf])
        got = post[i].tau if i in post else -math.inf
        on_disk = disk[i].tau if i in disk else -math.inf
        if got < need or on_disk < need:
            why = f"needed tau >= {need:.3f}, disk {on_disk:.3f}, served {got:.3f}"
            missing.append(f"agent {i}: {why}")
    n_pre = sum(1 for i in range(1, rec.n + 1) if acked[i] and acked[i][0][1] <= kill_t)
    return Check(
        "acked_rows_survive",
        len(post) == rec.n and not missing and n_pre == rec.n,
        f"rows served before the kill {len(pre)}, on disk after it {len(disk)}, served "
        f"after the restart {len(post)}; " + ("; ".join(missing) or "none missing"),
    )


@made_again_if_starved
def cloud_kill(seed: int, out: Path, base: RunRecord) -> FaultResult:
    """SIGKILL the cloud from outside at FAULT_T; the launcher's supervisor starts it again
    after ``supervision.backoff_s`` on the same SQLite file.  Its rows are read 0.5 s before
    the kill (served), right after it (the file) and once the supervisor found it ready."""
    pre = Action(FAULT_T - 0.5, "pre", _collect_rows("pre"))
    disk = Action(FAULT_T, "disk", lambda f, r: r.extras.update(disk=read_rows(cloud_db(f))))
    post = Action(FAULT_T, "post", when_restarted("cloud", _collect_rows("post")))
    rec, kill_t, ready_t, rec_s = fly_killed("cloud_kill", seed, out, "cloud", pre, disk, post)
    outage = [
        t
        for i in range(1, rec.n + 1)
        for t in rec.events(i, "timeout", "cloud download")
        if kill_t <= t <= ready_t + 0.5
    ]
    checks = [
        rows_survive_check(rec, kill_t),
        Check(
            "timeouts_counted",
            len(outage) >= rec.n,
            f"{len(outage)} download timeouts during the outage [{kill_t:.1f}, {ready_t:.1f}] s",
        ),
        # from 0.2 s after the kill (a command in flight) until the supervisor found it ready
        ride_out_check(rec, range(1, rec.n + 1), kill_t + 0.2, ready_t),
        *restart_checks(rec, "cloud", rec_s, "the restart"),
    ]
    notes = [
        f"outage {ready_t - kill_t:.1f} s (back-off {rec.cfg.supervision.backoff_s:.1f} s)",
        f"{len(outage)} download timeouts",
        "every acked row served after restart" if checks[0].ok else "ROWS MISSING",
    ]
    params = f"SIGKILL cloud at t={FAULT_T:.0f} s from outside; the launcher restarts it"
    return finish("cloud_kill", params, rec, base, checks, notes, rec_s)


@made_again_if_starved
def agent_restart(seed: int, out: Path, base: RunRecord) -> FaultResult:
    """SIGKILL agent 3 from outside at FAULT_T; the launcher's supervisor starts it again after
    ``supervision.backoff_s`` (RECOVERY_MISSION_S long: time to re-spread)."""
    role = f"agent-{VICTIM}"
    rec, kill_t, back_t, rec_s = fly_killed(
        "agent_restart", seed, out, role, mission_s=RECOVERY_MISSION_S
    )
    left = [t for t in rec.events(FOLLOWER, "neighbour_left") if t >= kill_t]
    joined = [t for t in rec.events(FOLLOWER, "neighbour_joined") if t >= kill_t]
    gone_t = rec.marks["kill.done"]
    again = [a for a in rec.probe.accesses.get(VICTIM, []) if a.t > gone_t]  # the new process
    first = again[0] if again else None
    checks = [
        Check(
            "neighbour_left_joined",
            bool(left) and bool(joined) and left[0] < joined[0],
            f"agent {FOLLOWER}: neighbour_left at {fmt(left[0] if left else None)} s, "
            f"neighbour_joined at {fmt(joined[0] if joined else None)} s "
            f"(kill {kill_t:.2f}, ready again {back_t:.2f})",
        ),
        Check(
            "rejoined_from_cloud",
            first is not None and first.beta_hat is not None,
            "first access after the restart: "
            + (f"t = {first.t:.2f} s, beta_hat = {first.beta_hat}" if first else "none"),
        ),
        *restart_checks(rec, role, rec_s, "the restart"),
    ]
    notes = [
        f"ready again {fmt(back_t - kill_t)} s after the kill "
        f"(back-off {rec.cfg.supervision.backoff_s:.1f} s)",
        f"left seen {fmt(left[0] - kill_t if left else None)} s after the kill",
        f"joined {fmt(joined[0] - back_t if joined else None)} s after ready",
        f"first access {fmt(first.t - back_t if first else None)} s after ready",
    ]
    params = f"SIGKILL agent {VICTIM} at t={FAULT_T:.0f} s from outside; the launcher restarts it"
    return finish("agent_restart", params, rec, base, checks, notes, rec_s)


def access_window(rec: RunRecord, agents: Sequence[int], t0: float, t1: float) -> int:
    return sum(1 for i in agents for t in rec.observer.accesses.get(i, []) if t0 <= t < t1)


# An agent that accesses just before its neighbour's next access can stay phase-locked by the
# separation guard, at up to 1.31 x Rule B's accesses (N = 5): two fault-free runs can differ
# by that much.  ON_PLAN_SLACK_S: scheduling slack.
PHASE_LOCK = 1.35
ON_PLAN_SLACK_S = 0.15


def off_plan(rec: RunRecord, agents: Sequence[int], t0: float, t1: float) -> int:
    """Accesses of ``agents`` in [t0, t1) that did not come when the previous access planned
    them (its τ_next, within ON_PLAN_SLACK_S): a retry, a re-plan, a late cloud."""
    late = 0
    for i in agents:
        xs = sorted(rec.probe.accesses.get(i, []), key=lambda a: a.t)
        for a, b in itertools.pairwise(xs):
            if t0 <= b.t < t1 and abs(b.t - a.tau_next) > ON_PLAN_SLACK_S:
                late += 1
    return late


def agent_partition(seed: int, out: Path, base: RunRecord) -> FaultResult:
    """Agent 3 alone cut off from the cloud for 6 s (its own ``links.cloud.partitions``), on the
    virtual clock: the cut is the agent's link model, as in its process."""
    t0, t1 = FAULT_T, FAULT_T + 6.0
    cfg = fault_config(seed)
    sets = {VICTIM: {"links.cloud.partitions": f"[[{t0}, {t1}]]"}}
    rec = run_virtual("agent_partition", cfg, out, agent_sets=sets, mission_s=RECOVERY_MISSION_S)
    tot = rec.agent_metrics(VICTIM).get("link_cloud", {})
    cut = sum(leg.get("dropped_partition", 0) for leg in tot.values())
    # the victim's follower accesses more often (the separation guard: a neighbour whose row is
    # overdue may have stopped); the others' accesses are compared with the baseline
    rest = [i for i in range(1, rec.n + 1) if i not in (VICTIM, FOLLOWER)]
    n_f, n_b = access_window(rec, rest, t0, t1), access_window(base, rest, t0, t1)
    moved = off_plan(rec, rest, t0, t1)
    cut_t = sum(1 for i in rest for t in rec.events(i, "timeout") if t0 <= t < t1)
    f_f, f_b = (access_window(r, [FOLLOWER], t0, t1) for r in (rec, base))
    # the angles that do not involve the victim: beta_i for i, i + 1 != victim
    pairs = [i for i in range(1, rec.n + 1) if VICTIM not in (i, i % rec.n + 1)]
    sub = [(t, d, [b[i - 1] for i in pairs]) for t, d, b in rec.series()]
    err = window_errors(sub, t0, t1, rec.n, 0.9)
    d_star = cfg.fleet.d_star
    undisturbed = err is not None and err[0] < TOL * d_star and err[1] < TOL * TWO_PI / rec.n
    back = [t for t in rec.observer.accesses.get(VICTIM, []) if t >= t1]
    rec_s = back[0] - t1 if back else math.nan
    recover_bound = max(cfg.cloud.retry_backoff_s) + cfg.cloud.request_timeout_s + 0.25
    checks = [
        Check(
            "cut_counted",
            cut > 0 and len(rec.events(VICTIM, "timeout")) > 0,
            f"agent {VICTIM}: {cut} messages dropped by the partition, "
            f"{len(rec.events(VICTIM, 'timeout'))} timeouts",
        ),
        ride_out_check(rec, [VICTIM], t0 + 0.5, t1),
        Check(
            "others_undisturbed",
            undisturbed
            and moved == 0
            and cut_t == 0
            and n_b / PHASE_LOCK - 3 <= n_f <= PHASE_LOCK * n_b + 3,
            f"during the cut (p90): |dist-D*| {fmt(err[0] if err else None, '.3f')} m, "
            f"|beta_i-2pi/N| for i in {pairs} {fmt(err[1] if err else None, '.3f')} rad; "
            f"agents {rest}: {moved} accesses off their plan, {cut_t} timeouts, {n_f} "
            f"accesses (baseline {n_b}, within the guard's phase lock x{PHASE_LOCK} ± 3); "
            f"agent {FOLLOWER}'s {f_f} (baseline {f_b})",
        ),
        # after a long cut the agent is at its last back-off step: its first attempt after the
        # cut comes within that step plus one request timeout (plus scheduling slack)
        Check(
            "recovered",
            bool(back) and rec_s < recover_bound,
            f"agent {VICTIM}'s first access after the cut {fmt(rec_s)} s after its end "
            f"(bound {recover_bound:.2f} s)",
        ),
    ]
    notes = [
        f"{cut} msgs cut",
        f"accesses of agents {rest} {n_f} vs {n_b} in baseline, agent {FOLLOWER}'s {f_f} vs {f_b}",
        f"first access {fmt(rec_s)} s after the cut",
    ]
    params = f"agent {VICTIM}: links.cloud partitions [[{t0:.0f}, {t1:.0f}]] (per-agent --set)"
    return finish("agent_partition", params, rec, base, checks, notes, rec_s)


@made_again_if_starved
def agent_netns(seed: int, out: Path, base: RunRecord) -> FaultResult:
    """Agent 3 in its own network namespace; its veth taken down for 3 s."""
    t0, t1 = FAULT_T, FAULT_T + 3.0
    params = f"agent {VICTIM} in its own netns, veth down [{t0:.0f}, {t1:.0f}) s"
    start = time.monotonic()
    reason = netns_capability()
    if reason is not None:
        return FaultResult.plain("agent_netns", params, f"skipped: {reason}", start)

    with veth_namespace() as ns:
        make = functools.partial(NetnsFleet, ns=ns, agent=VICTIM)
        cut = [Action(t0, "down", lambda f, r: set_link(ns, False))]
        cut.append(Action(t1, "up", lambda f, r: set_link(ns, True)))
        cfg, mission = fault_config(seed), RECOVERY_MISSION_S
        rec = run_fleet("agent_netns", cfg, out, make_fleet=make, mission_s=mission, actions=cut)
    others = [i for i in range(1, rec.n + 1) if i not in (VICTIM, FOLLOWER)]
    rates = {i: ride_out(rec, i, t0 + 0.5, t1) for i in others}
    back = [t for t in rec.observer.accesses.get(VICTIM, []) if t >= t1]
    rec_s = recovery_time(rec.series(), t0, t1, rec.n, rec.cfg.fleet.d_star, TOL)
    left = [t for t in rec.events(FOLLOWER, "neighbour_left") if t >= t0]
    told = [t for t in rec.events(FOLLOWER, "neighbour_held") if t >= t0]
    beta_min = rec.cfg.fleet.min_separation * TWO_PI / rec.n
    after = [beta for t, _, beta in rec.series() if t >= t0]
    gap = min((min(beta) for beta in after), default=math.nan)
    wound = sum(abs(sum(beta) - TWO_PI) > 1.0 for beta in after)  # samples of winding != 1
    held = [(t, x, y, 0.0) for t, x, y in rec.observer.poses.get(VICTIM, []) if t0 + 0.6 <= t <= t1]
    vmax = max((v for _, v in speeds(held)), default=math.nan)
    checks = [
        Check(
            "vehicle_held",
            math.isfinite(vmax) and vmax < 0.1,
            f"vehicle {VICTIM}: max horizontal speed over [{t0 + 0.6:.1f}, {t1:.1f}] s "
            f"{vmax:.3f} m/s (< 0.1)",
        ),
        # its commands cannot reach its radio either, so its vehicle stands: the others cannot
        # be undisturbed.  Its follower is told by the radio and stops behind it, the agents
        # behind the follower slow in turn, and no two vehicles come closer than beta_min / 2
        Check(
            "follower_told",
            bool(told) and told[0] - t0 < 1.0,
            f"agent {FOLLOWER} told {fmt(told[0] - t0 if told else None)} s after the cut "
            f"(< 1 s: the radio's 0.3 s staleness + its 10 Hz status + slack)",
        ),
        Check(
            "no_collision",
            gap > 0.5 * beta_min and wound == 0,
            f"smallest gap in the ring from the cut on {gap:.3f} rad (> beta_min/2 = "
            f"{0.5 * beta_min:.3f}); ring order kept ({wound} samples with winding != 1); "
            "others' angular speed vs last omega over the cut: "
            + ", ".join(f"{i}: {r:.2f}/{w:.2f}" for i, (r, w) in rates.items()),
        ),
        Check(
            "recovered",
            bool(back) and math.isfinite(rec_s),
            f"agent {VICTIM}'s first access after the cut at {fmt(back[0] if back else None)}"
            f" s; formation back {fmt(rec_s)} s after the link came up",
        ),
    ]
    notes = [
        f"first access {fmt(back[0] - t1 if back else None)} s after link up",
        f"vehicle held by the radio watchdog; agent {FOLLOWER} told "
        f"{fmt(told[0] - t0 if told else None)} s after the cut by the radio's status; "
        f"smallest gap {gap:.2f} rad",
        "liveliness " + ("lost" if left else "kept (Zenoh lease 10 s > cut)"),
    ]
    wall = time.monotonic() - start
    return finish("agent_netns", params, rec, base, checks, notes, rec_s, wall_s=wall)

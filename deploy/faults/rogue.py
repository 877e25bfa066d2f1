"""The rogue-client scenario: forged rows, poses and commands against a secured process fleet.

From FAULT_T, an outsider without credentials tries to open a Zenoh session on the router and
on the cloud's direct link; an insider holding agent 2's credentials (from the run's secrets
folder) puts, at RATE_HZ for BURST_S, every forgery of :func:`forgeries`: rows for agent 1,
its own row with τ = 1e9 and ω = 5 (and with ω beyond κ(α + 2π), and with τ_next < τ), poses
of vehicles 1 and 2, commands to vehicle 1 and implausible commands to its own vehicle.  A
watcher with the observer's identity subscribes to the keys the insider writes, to tell what
passed the router; the insider hears the cloud's answers on its own reply key.

Mission checks: the formation, and no two vehicles closer than the separation distance (the
chord of β_min on the circle); then every forgery refused and counted by its receiver (the
cloud's error reply and its ``rejected.<reason>``, the radio's ``commands.refused.<reason>``)
or denied by the ACL (the watcher saw none of them, and the cloud counted none from the link).
"""

from __future__ import annotations

import contextlib
import math
import threading
import time
from collections import Counter
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from agent.core.row import CloudRow
from deploy.base import wire
from deploy.base.plausibility import omega_max, row_refusal
from deploy.base.security import OBSERVER, agent_identity, router_locator
from deploy.base.session import client_config, cloud_link_config, open_session
from deploy.faults.analysis import fmt, in_tolerance
from deploy.faults.checks import finish
from deploy.faults.rerun import made_again_if_starved
from deploy.faults.results import Check, FaultResult
from deploy.faults.runner import Action, RunRecord, fault_config, run_fleet
from deploy.faults.settings import FAULT_T, TOL
from deploy.launch.up import Fleet

INSIDER = 2  # whose credentials the insider holds
VICTIM = 1  # the agent whose row, pose and commands it forges
RATE_HZ = 20.0
BURST_S = 3.0
SETTLE_S = 3.0  # longest wait for a route to be live, or for the cloud's last answer [s]
FORGED_SEQ = 2**62  # a sequence number far above any real one
FORGED_TAU = 1e9  # a time [s] far ahead of any mission's
PHI = (1.0, 0.0)

Build = Callable[[float, int], wire.Message]  # (mission time, request id) -> message


@dataclass(frozen=True, slots=True)
class Forgery:
    """One kind of forged message: put on ``key(p)`` over the ``via`` session ("router", or
    "link": the access channel); ``expect`` is the receiver's reason to refuse it, or "acl"."""

    name: str
    via: str
    key: Callable[[str], str]
    build: Build
    expect: str


def _upload(row: Callable[[float], CloudRow]) -> Build:
    return lambda t, req: wire.RowUpload(req, row(t))


def forgeries(w_bad: float) -> tuple[Forgery, ...]:
    """Every kind of forged message; ``w_bad`` [rad/s] an ω beyond κ(α + 2π)."""
    return (
        Forgery(
            "own_row_future",
            "link",
            lambda p: wire.request_key(p, INSIDER),
            _upload(lambda t: CloudRow(INSIDER, FORGED_TAU, PHI, 5.0, FORGED_TAU + 1)),
            "future_tau",
        ),
        Forgery(
            "own_row_omega",
            "link",
            lambda p: wire.request_key(p, INSIDER),
            _upload(lambda t: CloudRow(INSIDER, t, PHI, w_bad, t + 1.0)),
            "omega_range",
        ),
        Forgery(
            "own_row_tau_next",
            "link",
            lambda p: wire.request_key(p, INSIDER),
            _upload(lambda t: CloudRow(INSIDER, t, PHI, 0.5, t - 1.0)),
            "tau_next_before_tau",
        ),
        Forgery(
            "row_of_1_own_channel",
            "link",
            lambda p: wire.request_key(p, INSIDER),
            _upload(lambda t: CloudRow(VICTIM, t, PHI, 0.5, t + 1.0)),
            "key_mismatch",
        ),
        Forgery(
            "row_of_1_its_channel_link",
            "link",
            lambda p: wire.request_key(p, VICTIM),
            _upload(lambda t: CloudRow(VICTIM, FORGED_TAU, PHI, 0.5, FORGED_TAU + 1)),
            "acl",
        ),
        Forgery(
            "row_of_1_its_channel_router",
            "router",
            lambda p: wire.request_key(p, VICTIM),
            _upload(lambda t: CloudRow(VICTIM, FORGED_TAU, PHI, 0.5, FORGED_TAU + 1)),
            "acl",
        ),
        Forgery(
            "pose_1_future",
            "router",
            lambda p: wire.pose_key(p, VICTIM),
            lambda t, req: wire.Pose(VICTIM, FORGED_TAU, 3.0, 3.0, 1.0, FORGED_SEQ),
            "acl",
        ),
        Forgery(
            "pose_2_now",
            "router",
            lambda p: wire.pose_key(p, INSIDER),
            lambda t, req: wire.Pose(INSIDER, t, -3.0, 0.0, 1.0, FORGED_SEQ),
            "acl",
        ),
        Forgery(
            "command_1",
            "router",
            lambda p: wire.cmd_key(p, VICTIM),
            lambda t, req: wire.VelocityCommand(VICTIM, t, 1.5, 0.0, 0.0, FORGED_SEQ, t),
            "acl",
        ),
        Forgery(
            "own_command_future",
            "router",
            lambda p: wire.cmd_key(p, INSIDER),
            lambda t, req: wire.VelocityCommand(
                INSIDER, FORGED_TAU, 1.5, 0.0, 0.0, FORGED_SEQ, FORGED_TAU
            ),
            "future_command",
        ),
        Forgery(
            "own_command_fast",
            "router",
            lambda p: wire.cmd_key(p, INSIDER),
            lambda t, req: wire.VelocityCommand(INSIDER, t, 40.0, 0.0, 0.0, FORGED_SEQ, t),
            "too_fast",
        ),
    )


@dataclass(slots=True)
class Tally:
    """What the rogue did and saw: per forgery, the messages put, those the watcher saw pass
    the router and the cloud's answers (reason -> count); the outsider's attempts
    (endpoint -> what happened); errors of the rogue itself."""

    forgeries: tuple[Forgery, ...] = ()
    sent: Counter[str] = field(default_factory=Counter)
    seen: Counter[str] = field(default_factory=Counter)
    answers: dict[str, Counter[str]] = field(default_factory=dict)
    outsider: dict[str, str] = field(default_factory=dict)
    route_live: dict[str, bool] = field(default_factory=dict)
    errors: list[str] = field(default_factory=list)
    payloads: dict[bytes, str] = field(default_factory=dict)  # forged payload -> its name
    asked: dict[int, str] = field(default_factory=dict)  # request id -> forgery name

    def on_watched(self, sample: Any) -> None:
        name = self.payloads.get(sample.payload.to_bytes())
        if name is not None:
            self.seen[name] += 1

    def on_reply(self, sample: Any) -> None:
        with contextlib.suppress(wire.WireError):
            reply = wire.decode(sample.payload.to_bytes(), wire.CloudReply)
            name = self.asked.get(reply.req)
            if name is not None:
                body = reply.body
                reason = body.reason if isinstance(body, wire.WriteAck | wire.ErrorReply) else "row"
                self.answers.setdefault(name, Counter())[reason] += 1


class Rogue:
    """The outsider, the insider and the watcher, run in a thread of the test process."""

    def __init__(self, cfg: Any, secrets: Path, epoch: float) -> None:
        self.cfg, self.secrets, self.epoch = cfg, secrets, epoch
        self.p = cfg.key_prefix
        w_bad = 2.0 * omega_max(cfg.fleet.kappa, cfg.fleet.alpha)
        self.tally = Tally(forgeries(w_bad))
        self._thread = threading.Thread(target=self._run, name="rogue", daemon=True)
        self._next_req = 0

    def start(self, fleet: Fleet, rec: RunRecord) -> None:
        rec.extras["rogue"] = self.tally
        self._thread.start()

    def join(self, fleet: Fleet, rec: RunRecord) -> None:
        self._thread.join(BURST_S + 4 * SETTLE_S)
        if self._thread.is_alive():
            self.tally.errors.append("the rogue did not finish in time")

    def _now(self) -> float:
        return time.time() - self.epoch

    def _req(self, name: str) -> int:
        self._next_req += 1
        self.tally.asked[self._next_req] = name
        return self._next_req

    def _run(self) -> None:
        try:
            self._outsider()
            with self._sessions() as (router, link):
                self._insider(router, link)
        except Exception as exc:  # the rogue's own failure is a failed check, not a crash
            self.tally.errors.append(f"{type(exc).__name__}: {exc}")

    def _outsider(self) -> None:
        """No credentials: a session on each endpoint must be refused."""
        import zenoh

        for endpoint in (router_locator(self.cfg), self.cfg.cloud_direct):
            if not endpoint:
                continue
            try:
                session = zenoh.open(client_config([endpoint]))
            except zenoh.ZError as exc:
                self.tally.outsider[endpoint] = f"refused ({str(exc)[:60]})"
                continue
            with session:
                t = self._now()
                forged = wire.Pose(VICTIM, t, 3.0, 3.0, 1.0, FORGED_SEQ)
                session.put(wire.pose_key(self.p, VICTIM), wire.encode(forged))
                self.tally.outsider[endpoint] = "opened a session"

    @contextlib.contextmanager
    def _sessions(self) -> Iterator[tuple[Any, Any]]:
        """The insider's sessions (router, access channel) and the watcher, all closed after."""
        me = (self.secrets, agent_identity(INSIDER))
        with contextlib.ExitStack() as stack:
            connect = [router_locator(self.cfg)]
            router = stack.enter_context(open_session(client_config(connect, me), 5.0))
            link = router
            if self.cfg.cloud_direct:
                conf = cloud_link_config([self.cfg.cloud_direct], me)
                link = stack.enter_context(open_session(conf, 5.0))
            watcher = stack.enter_context(
                open_session(client_config(connect, (self.secrets, OBSERVER)), 5.0)
            )
            keys = [wire.request_key(self.p, VICTIM), wire.pose_key(self.p, "*")]
            keys.append(wire.cmd_key(self.p, "*"))
            subs = [watcher.declare_subscriber(k, self.tally.on_watched) for k in keys]
            subs.append(
                link.declare_subscriber(wire.reply_key(self.p, INSIDER), self.tally.on_reply)
            )
            for sub in subs:
                stack.callback(sub.undeclare)
            yield router, link

    def _until(self, live: Callable[[], bool], poke: Callable[[], None]) -> bool:
        deadline = time.monotonic() + SETTLE_S
        while time.monotonic() < deadline:
            poke()
            time.sleep(0.05)
            if live():
                return True
        return False

    def _insider(self, router: Any, link: Any) -> None:
        """Make both paths live (a read of its own row answered; a stale command of its own
        seen by the watcher), put every forgery at RATE_HZ for BURST_S, wait for the answers."""
        tally, p = self.tally, self.p

        def read_own() -> None:
            link.put(
                wire.request_key(p, INSIDER),
                wire.encode(wire.RowRequest(self._req("warm"), INSIDER)),
            )

        def stale_command() -> None:  # seq 0: the radio's watchdog drops it as old
            t = self._now()
            cmd = wire.VelocityCommand(INSIDER, t, 0.0, 0.0, 0.0, 0, t)
            data = wire.encode(cmd)
            tally.payloads[data] = "warm_command"
            router.put(wire.cmd_key(p, INSIDER), data)

        tally.route_live["link"] = self._until(lambda: "warm" in tally.answers, read_own)
        tally.route_live["router"] = self._until(
            lambda: tally.seen["warm_command"] > 0, stale_command
        )
        sessions = {"router": router, "link": link}
        end = time.monotonic() + BURST_S
        while time.monotonic() < end:
            for f in tally.forgeries:
                data = wire.encode(f.build(self._now(), self._req(f.name)))
                tally.payloads[data] = f.name
                sessions[f.via].put(f.key(p), data)
                tally.sent[f.name] += 1
            time.sleep(1.0 / RATE_HZ)
        answered = [f.name for f in tally.forgeries if f.via == "link" and f.expect != "acl"]
        deadline = time.monotonic() + SETTLE_S
        while time.monotonic() < deadline and any(
            sum(tally.answers.get(n, Counter()).values()) < tally.sent[n] for n in answered
        ):
            time.sleep(0.05)


# --------------------------------------------------------------------------- the checks


def first_formed(rec: RunRecord) -> float:
    """The first time [s] the formation was within TOL (NaN: never)."""
    samples = in_tolerance(rec.series(), rec.n, rec.cfg.fleet.d_star, TOL)
    return next((t for t, ok in samples if ok), math.nan)


def closest_approach(
    rec: RunRecord, t_from: float = -math.inf, dt: float = 0.02
) -> tuple[float, float, int, int]:
    """(distance [m], t [s], i, j) of the two vehicles that came closest from ``t_from`` on
    over the common span of their poses (interpolated every ``dt``)."""
    tracks = {i: np.array(ps) for i, ps in rec.observer.poses.items() if len(ps) > 1}
    if len(tracks) < rec.n:
        return math.nan, math.nan, 0, 0
    t0 = max(t_from, *(tr[0, 0] for tr in tracks.values()))
    t1 = min(tr[-1, 0] for tr in tracks.values())
    ts = np.arange(t0, t1, dt)
    xy = {
        i: (np.interp(ts, tr[:, 0], tr[:, 1]), np.interp(ts, tr[:, 0], tr[:, 2]))
        for i, tr in tracks.items()
    }
    best = (math.inf, math.nan, 0, 0)
    for i in xy:
        for j in xy:
            if j <= i:
                continue
            d = np.hypot(xy[i][0] - xy[j][0], xy[i][1] - xy[j][1])
            k = int(np.argmin(d))
            if d[k] < best[0]:
                best = (float(d[k]), float(ts[k]), i, j)
    return best


def separation_distance(rec: RunRecord) -> float:
    """2 D* sin(β_min / 2) [m]: neighbours β_min apart on the circle (β_min = fleet.min_separation
    of 2π/N)."""
    f = rec.cfg.fleet
    beta_min = f.min_separation * 2.0 * math.pi / f.n
    return 2.0 * f.d_star * math.sin(beta_min / 2.0)


def _values(rec: RunRecord, name: str) -> dict[str, Any]:
    m = rec.processes.get(name, {})
    return dict(m.get("values", m))


def acl_check(rec: RunRecord, tally: Tally) -> Check:
    denied = [f.name for f in tally.forgeries if f.expect == "acl"]
    passed = {n: tally.seen[n] for n in denied if tally.seen[n]}
    cloud = _values(rec, "cloud")
    from_link = int(cloud.get("rejected.future_tau", 0)) - tally.answers.get(
        "own_row_future", Counter()
    ).get("future_tau", 0)
    reached = {i: rec.agent_metrics(i).get("refused", {}).get("future_pose", 0) for i in (1, 2)}
    ok = (
        not passed
        and from_link == 0
        and all(tally.route_live.values())
        and not any(reached.values())
    )
    detail = (
        f"{sum(tally.sent[n] for n in denied)} puts on keys agent {INSIDER} does not own; seen "
        f"past the router: {passed or 'none'}; rows of agent {VICTIM} the cloud counted from "
        f"the link: {from_link}; future poses reaching agents 1, 2: {reached}; routes live "
        f"(an answer, a stale command seen): {tally.route_live}"
    )
    return Check("acl_denied", ok, detail)


def cloud_check(rec: RunRecord, tally: Tally) -> Check:
    """Every forged upload the cloud received answered with its reason, counted, not stored."""
    cloud = _values(rec, "cloud")
    parts, ok = [], True
    for f in tally.forgeries:
        if f.via != "link" or f.expect == "acl":
            continue
        got = tally.answers.get(f.name, Counter())
        counted = int(cloud.get(f"rejected.{f.expect}", 0))
        ok &= got.get(f.expect, 0) == tally.sent[f.name] > 0 and counted >= tally.sent[f.name]
        parts.append(f"{f.name}: {tally.sent[f.name]} put, answered {dict(got)}, counted {counted}")
    w_max = omega_max(rec.cfg.fleet.kappa, rec.cfg.fleet.alpha)
    skew = rec.cfg.plausibility.max_skew_s
    bad = {
        i: r
        for i, r in rec.rows.items()
        if r.tau >= FORGED_TAU or row_refusal(r, None, skew, w_max) is not None
    }
    ok &= not bad and len(rec.rows) == rec.n
    return Check(
        "cloud_refused", ok, "; ".join(parts) + f"; implausible rows stored: {bad or 'none'}"
    )


def radio_check(rec: RunRecord, tally: Tally) -> Check:
    radio = _values(rec, f"radio-{rec.cfg.radios[0].name}")
    parts, ok = [], True
    for f in tally.forgeries:
        if f.expect not in ("future_command", "too_fast"):
            continue
        counted = int(radio.get(f"commands.refused.{f.expect}", 0))
        ok &= counted == tally.seen[f.name] > 0
        parts.append(
            f"{f.name}: {tally.sent[f.name]} put, {tally.seen[f.name]} delivered, refused {counted}"
        )
    return Check("radio_refused", ok, "; ".join(parts))


@made_again_if_starved
def rogue_client(seed: int, out: Path, base: RunRecord) -> FaultResult:
    """Forged rows, poses and commands from an outsider and from agent 2's credentials."""
    cfg = fault_config(seed, {"zenoh.auth.enabled": "true"})
    holder: dict[str, Rogue] = {}

    def start(fleet: Fleet, rec: RunRecord) -> None:
        if fleet.secrets is None:
            raise RuntimeError("rogue_client: the fleet runs without credentials")
        holder["rogue"] = Rogue(fleet.cfg, fleet.secrets, fleet.epoch)
        holder["rogue"].start(fleet, rec)

    def join(fleet: Fleet, rec: RunRecord) -> None:
        holder["rogue"].join(fleet, rec)

    acts = [
        Action(FAULT_T, "rogue", start),
        Action(FAULT_T + BURST_S + 2 * SETTLE_S, "rogue.done", join),
    ]
    rec = run_fleet("rogue_client", cfg, out, actions=acts)
    tally: Tally = rec.extras["rogue"]
    formed = first_formed(rec)  # converging vehicles off the circle may pass closer
    d, t, i, j = closest_approach(rec, formed if math.isfinite(formed) else math.inf)
    d_all = closest_approach(rec)[0]
    d_sep = separation_distance(rec)
    locked = bool(tally.outsider) and all(v.startswith("refused") for v in tally.outsider.values())
    checks = [
        Check(
            "separation",
            d >= d_sep,
            f"from the first formation (10 %) at t = {fmt(formed, '.1f')} s on, closest "
            f"vehicles {i}, {j}: {d:.3f} m at t = {fmt(t, '.1f')} s (separation {d_sep:.3f} m)",
        ),
        Check("outsider_locked_out", locked, f"sessions without credentials: {tally.outsider}"),
        acl_check(rec, tally),
        cloud_check(rec, tally),
        radio_check(rec, tally),
        Check("rogue_ran", not tally.errors, "; ".join(tally.errors) or "no error"),
    ]
    notes = [
        f"{sum(tally.sent.values())} forged messages in {BURST_S:.0f} s from t = {FAULT_T:.0f} s",
        f"closest approach {d:.2f} m once formed (t = {fmt(formed, '.1f')} s), "
        f"{d_all:.2f} m from the start",
    ]
    text = f"outsider + agent {INSIDER}'s credentials: {len(tally.forgeries)} forgeries at "
    text += f"{RATE_HZ:.0f} Hz for {BURST_S:.0f} s, zenoh.auth on"
    return finish("rogue_client", text, rec, base, checks, notes)

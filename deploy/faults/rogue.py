"""The rogue-client scenario (docs/FAULTS.md): an outsider without credentials, an insider
with agent 2's putting every :func:`forgeries`, and a watcher with the observer's identity
telling what passed the router, against a secured process fleet."""

from __future__ import annotations

import contextlib
import itertools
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
    """One kind of forged message: put on ``key(prefix, owner)`` over the ``via`` session
    ("router", or "link": the access channel); ``expect`` is the receiver's reason to refuse
    it, or "acl"."""

    name: str
    via: str
    key: Callable[[str, int], str]
    owner: int
    build: Build
    expect: str


def _upload(agent: int, omega: float, lead: float = 1.0, at: float | None = None) -> Build:
    """A row of ``agent`` with τ = ``at`` (None: now) and τ_next = τ + ``lead``."""

    def build(t: float, req: int) -> wire.Message:
        tau = t if at is None else at
        return wire.RowUpload(req, CloudRow(agent, tau, PHI, omega, tau + lead))

    return build


def _pose(agent: int, x: float, y: float, at: float | None = None) -> Build:
    def build(t: float, req: int) -> wire.Message:
        return wire.Pose(agent, t if at is None else at, x, y, 1.0, FORGED_SEQ)

    return build


def _command(agent: int, vx: float, at: float | None = None) -> Build:
    def build(t: float, req: int) -> wire.Message:
        stamp = t if at is None else at
        return wire.VelocityCommand(agent, stamp, vx, 0.0, 0.0, FORGED_SEQ, stamp)

    return build


def forgeries(w_bad: float) -> tuple[Forgery, ...]:
    """Every kind of forged message; ``w_bad`` [rad/s] an ω beyond κ(α + 2π)."""
    req, pose, cmd = wire.request_key, wire.pose_key, wire.cmd_key
    own_future, own_back = _upload(INSIDER, 5.0, at=FORGED_TAU), _upload(INSIDER, 0.5, -1.0)
    future_row, future_cmd = _upload(VICTIM, 0.5, at=FORGED_TAU), _command(INSIDER, 1.5, FORGED_TAU)
    future_pose = _pose(VICTIM, 3.0, 3.0, FORGED_TAU)
    return (
        Forgery("own_row_future", "link", req, INSIDER, own_future, "future_tau"),
        Forgery("own_row_omega", "link", req, INSIDER, _upload(INSIDER, w_bad), "omega_range"),
        Forgery("own_row_tau_next", "link", req, INSIDER, own_back, "tau_next_before_tau"),
        Forgery("row_of_1_own_channel", "link", req, INSIDER, _upload(VICTIM, 0.5), "key_mismatch"),
        Forgery("row_of_1_its_channel_link", "link", req, VICTIM, future_row, "acl"),
        Forgery("row_of_1_its_channel_router", "router", req, VICTIM, future_row, "acl"),
        Forgery("pose_1_future", "router", pose, VICTIM, future_pose, "acl"),
        Forgery("pose_2_now", "router", pose, INSIDER, _pose(INSIDER, -3.0, 0.0), "acl"),
        Forgery("command_1", "router", cmd, VICTIM, _command(VICTIM, 1.5), "acl"),
        Forgery("own_command_future", "router", cmd, INSIDER, future_cmd, "future_command"),
        Forgery("own_command_fast", "router", cmd, INSIDER, _command(INSIDER, 40.0), "too_fast"),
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

    def answered(self, name: str) -> Counter[str]:  # read from another thread: never inserts
        return self.answers.get(name, Counter())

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

    def __init__(self, fleet: Fleet, secrets: Path) -> None:
        self.cfg, self.secrets, self.epoch = fleet.cfg, secrets, fleet.epoch
        self.p = self.cfg.key_prefix
        w_bad = 2.0 * omega_max(self.cfg.fleet.kappa, self.cfg.fleet.alpha)
        self.tally = Tally(forgeries(w_bad))
        self.thread = threading.Thread(target=self._run, name="rogue", daemon=True)
        self._next_req = 0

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

        for endpoint in filter(None, (router_locator(self.cfg), self.cfg.cloud_direct)):
            try:
                session = zenoh.open(client_config([endpoint]))
            except zenoh.ZError as exc:
                self.tally.outsider[endpoint] = f"refused ({str(exc)[:60]})"
                continue
            with session:
                forged = _pose(VICTIM, 3.0, 3.0)(self._now(), 0)
                session.put(wire.pose_key(self.p, VICTIM), wire.encode(forged))
                self.tally.outsider[endpoint] = "opened a session"

    @contextlib.contextmanager
    def _sessions(self) -> Iterator[tuple[Any, Any]]:
        """The insider's sessions (router, access channel) and the watcher, all closed after."""
        me, connect = (self.secrets, agent_identity(INSIDER)), [router_locator(self.cfg)]
        with contextlib.ExitStack() as stack:
            router = link = stack.enter_context(open_session(client_config(connect, me), 5.0))
            if self.cfg.cloud_direct:
                conf = cloud_link_config([self.cfg.cloud_direct], me)
                link = stack.enter_context(open_session(conf, 5.0))
            watcher = stack.enter_context(
                open_session(client_config(connect, (self.secrets, OBSERVER)), 5.0)
            )
            p = self.p
            keys = [wire.request_key(p, VICTIM), wire.pose_key(p, "*"), wire.cmd_key(p, "*")]
            subs = [(watcher, key, self.tally.on_watched) for key in keys]
            subs.append((link, wire.reply_key(p, INSIDER), self.tally.on_reply))
            for session, key, callback in subs:
                stack.callback(session.declare_subscriber(key, callback).undeclare)
            yield router, link

    def _until(self, done: Callable[[], bool], poke: Callable[[], None] = lambda: None) -> bool:
        """``poke()`` every 50 ms until ``done()``, at most SETTLE_S; whether it was done."""
        deadline = time.monotonic() + SETTLE_S
        while time.monotonic() < deadline:
            poke()
            time.sleep(0.05)
            if done():
                return True
        return False

    def _insider(self, router: Any, link: Any) -> None:
        """Make both paths live (a read of its own row answered; a stale command of its own
        seen by the watcher), put every forgery at RATE_HZ for BURST_S, wait for the answers."""
        tally, p = self.tally, self.p

        def read_own() -> None:
            request = wire.RowRequest(self._req("warm"), INSIDER)
            link.put(wire.request_key(p, INSIDER), wire.encode(request))

        def stale_command() -> None:  # seq 0: the radio's watchdog drops it as old
            t = self._now()
            data = wire.encode(wire.VelocityCommand(INSIDER, t, 0.0, 0.0, 0.0, 0, t))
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
                sessions[f.via].put(f.key(p, f.owner), data)
                tally.sent[f.name] += 1
            time.sleep(1.0 / RATE_HZ)
        answered = [f.name for f in _refused_by(tally, "link")]
        self._until(lambda: all(tally.answered(n).total() >= tally.sent[n] for n in answered))


def _refused_by(tally: Tally, via: str) -> list[Forgery]:
    """The forgeries put over ``via`` that its receiver (not the ACL) must refuse."""
    return [f for f in tally.forgeries if f.via == via and f.expect != "acl"]


# --------------------------------------------------------------------------- the checks


def closest_approach(
    rec: RunRecord, t_from: float = -math.inf, dt: float = 0.02
) -> tuple[float, float, int, int]:
    """(distance [m], t [s], i, j) of the two vehicles that came closest from ``t_from`` on
    over the common span of their poses (interpolated every ``dt``)."""
    tracks = {i: np.array(ps) for i, ps in rec.observer.poses.items() if len(ps) > 1}
    if len(tracks) < rec.n:
        return math.nan, math.nan, 0, 0
    t0 = max(t_from, *(tr[0, 0] for tr in tracks.values()))
    ts = np.arange(t0, min(tr[-1, 0] for tr in tracks.values()), dt)
    xy = {  # positions as x + iy
        i: np.interp(ts, tr[:, 0], tr[:, 1]) + 1j * np.interp(ts, tr[:, 0], tr[:, 2])
        for i, tr in tracks.items()
    }
    best = (math.inf, math.nan, 0, 0)
    for i, j in itertools.combinations(sorted(xy), 2):
        d = np.abs(xy[i] - xy[j])
        k = int(np.argmin(d))
        if d[k] < best[0]:
            best = (float(d[k]), float(ts[k]), i, j)
    return best


def _values(rec: RunRecord, name: str) -> dict[str, Any]:
    m = rec.processes.get(name, {})
    return dict(m.get("values", m))


def acl_check(rec: RunRecord, tally: Tally) -> Check:
    denied = [f.name for f in tally.forgeries if f.expect == "acl"]
    passed = {n: tally.seen[n] for n in denied if tally.seen[n]}
    rejected = int(_values(rec, "cloud").get("rejected.future_tau", 0))
    from_link = rejected - tally.answered("own_row_future")["future_tau"]
    reached = {i: rec.agent_metrics(i).get("refused", {}).get("future_pose", 0) for i in (1, 2)}
    ok = not passed and from_link == 0 and all(tally.route_live.values())
    detail = (
        f"{sum(tally.sent[n] for n in denied)} puts on keys agent {INSIDER} does not own; seen "
        f"past the router: {passed or 'none'}; rows of agent {VICTIM} the cloud counted from "
        f"the link: {from_link}; future poses reaching agents 1, 2: {reached}; routes live "
        f"(an answer, a stale command seen): {tally.route_live}"
    )
    return Check("acl_denied", ok and not any(reached.values()), detail)


def cloud_check(rec: RunRecord, tally: Tally) -> Check:
    """Every forged upload the cloud received answered with its reason, counted, not stored."""
    cloud = _values(rec, "cloud")
    parts, ok = [], True
    for f in _refused_by(tally, "link"):
        got, sent = tally.answered(f.name), tally.sent[f.name]
        counted = int(cloud.get(f"rejected.{f.expect}", 0))
        ok &= got[f.expect] == sent > 0 and counted >= sent
        parts.append(f"{f.name}: {sent} put, answered {dict(got)}, counted {counted}")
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
    for f in _refused_by(tally, "router"):
        counted, seen = int(radio.get(f"commands.refused.{f.expect}", 0)), tally.seen[f.name]
        ok &= counted == seen > 0
        parts.append(f"{f.name}: {tally.sent[f.name]} put, {seen} delivered, refused {counted}")
    return Check("radio_refused", ok, "; ".join(parts))


@made_again_if_starved
def rogue_client(seed: int, out: Path, base: RunRecord) -> FaultResult:
    """Forged rows, poses and commands from an outsider and from agent 2's credentials."""
    cfg = fault_config(seed, {"zenoh.auth.enabled": "true"})

    def start(fleet: Fleet, rec: RunRecord) -> None:
        if fleet.secrets is None:
            raise RuntimeError("rogue_client: the fleet runs without credentials")
        rogue = rec.extras["rogue"] = Rogue(fleet, fleet.secrets)
        rogue.thread.start()

    def join(fleet: Fleet, rec: RunRecord) -> None:
        rogue = rec.extras["rogue"]
        rogue.thread.join(BURST_S + 4 * SETTLE_S)
        if rogue.thread.is_alive():
            rogue.tally.errors.append("the rogue did not finish in time")

    acts = [
        Action(FAULT_T, "rogue", start),
        Action(FAULT_T + BURST_S + 2 * SETTLE_S, "rogue.done", join),
    ]
    rec = run_fleet("rogue_client", cfg, out, actions=acts)
    tally: Tally = rec.extras["rogue"].tally
    # from the first formation within TOL: converging vehicles off the circle may pass closer
    samples = in_tolerance(rec.series(), rec.n, cfg.fleet.d_star, TOL)
    formed = next((t for t, ok in samples if ok), math.nan)
    d, t, i, j = closest_approach(rec, formed if math.isfinite(formed) else math.inf)
    # neighbours β_min = fleet.min_separation of 2π/N apart on the circle: 2 D* sin(β_min / 2)
    f, d_all = cfg.fleet, closest_approach(rec)[0]
    d_sep = 2.0 * f.d_star * math.sin(f.min_separation * math.pi / f.n)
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

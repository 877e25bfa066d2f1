"""What a run looked like from outside: poses and agent events in, mission metrics out.

Pure (no Zenoh).  Angles and distances come from the mocap poses (truth plus the mocap's noise)
against the configured target.  The formation is judged against the ring in force at each
instant (the cloud's ``RingState``, :meth:`Observer.on_ring`): only its members' vehicles, each
angle to the next member, the target spacing 2π/N_live.
"""

from __future__ import annotations

import math
from bisect import bisect_left, bisect_right
from dataclasses import dataclass, field
from typing import Any

from agent.core.geometry import TWO_PI, angle_ccw, bearing
from agent.core.membership import Ring, full_ring
from deploy.base import wire
from world.sim.metrics import closest_pair, winding_number


@dataclass(slots=True)
class Observer:
    n: int
    target: tuple[float, float]
    d_star: float
    sample_period: float = 0.05
    poses: dict[int, list[tuple[float, float, float]]] = field(default_factory=dict)
    accesses: dict[int, list[float]] = field(default_factory=dict)
    measurements: dict[int, list[float]] = field(default_factory=dict)
    timeouts: dict[int, int] = field(default_factory=dict)
    events: list[tuple[float, int, str, str]] = field(default_factory=list)
    rings: list[tuple[float, Ring]] = field(default_factory=list)  # (from t [s], ring)
    _last_pose_seq: dict[int, int] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not self.rings:
            self.rings.append((-math.inf, full_ring(self.n)))

    def on_ring(self, t: float, msg: wire.RingState) -> None:
        """The cloud's ring, seen at mission time ``t``: a newer version is in force from
        ``t`` on (an older or repeated one is ignored; members outside 1..n too)."""
        if msg.version <= self.rings[-1][1].version:
            return
        members = tuple(a for a in msg.members if a <= self.n)
        self.rings.append((max(t, self.rings[-1][0]), Ring(msg.version, members)))

    def ring_at(self, t: float) -> Ring:
        return self.rings[max(bisect_right(self.rings, t, key=lambda r: r[0]) - 1, 0)][1]

    def ring_history(self) -> list[dict[str, Any]]:
        """Every ring seen: version, members and the mission time [s] it came in force (None:
        from the start)."""
        return [
            {"version": r.version, "members": list(r.members), "t": t if math.isfinite(t) else None}
            for t, r in self.rings
        ]

    def on_pose(self, p: wire.Pose) -> None:
        """Keep one pose per agent every ``sample_period`` [s]; one whose ``seq`` is not newer
        than the last kept (a replay) is dropped."""
        ps = self.poses.get(p.agent)
        if p.seq <= self._last_pose_seq.get(p.agent, -1) or (
            ps and p.t - ps[-1][0] < 0.999 * self.sample_period
        ):
            return
        self._last_pose_seq[p.agent] = p.seq
        self.poses.setdefault(p.agent, []).append((p.t, p.x, p.y))

    def on_event(self, e: wire.AgentEvent) -> None:
        if e.kind == "access":
            self.accesses.setdefault(e.agent, []).append(e.t)
        elif e.kind == "measurement":
            self.measurements.setdefault(e.agent, []).append(e.t)
        elif e.kind == "timeout":
            self.timeouts[e.agent] = self.timeouts.get(e.agent, 0) + 1
        if e.kind not in ("access", "measurement"):
            self.events.append((e.t, e.agent, e.kind, e.detail))

    def _at(self, agent: int, t: float) -> tuple[float, float] | None:
        """The agent's position at t, interpolated between the kept poses around t (held
        outside them): agents' kept poses need not share instants."""
        ps = self.poses.get(agent)
        if not ps:
            return None
        k = bisect_left(ps, (t, -math.inf, -math.inf))
        if k == 0:
            return ps[0][1], ps[0][2]
        if k == len(ps):
            return ps[-1][1], ps[-1][2]
        (t0, x0, y0), (t1, x1, y1) = ps[k - 1], ps[k]
        w = 0.0 if t1 <= t0 else (t - t0) / (t1 - t0)
        return x0 + w * (x1 - x0), y0 + w * (y1 - y0)

    def common_time(self) -> float | None:
        """The latest time every vehicle of the current ring has a pose for (None until all
        have one, or with nobody on the ring)."""
        members = self.rings[-1][1].members
        if not members or any(a not in self.poses for a in members):
            return None
        return min(self.poses[a][-1][0] for a in members)

    def snapshot(self, t: float) -> tuple[list[float], list[float]] | None:
        """(distance errors ‖y_i − x‖ − D*, angles β_i to the next member) of the members of
        the ring in force at t, or None without their poses."""
        members = self.ring_at(t).members
        ys = [self._at(i, t) for i in members]
        if not ys or any(y is None for y in ys):
            return None
        pts = [y for y in ys if y is not None]
        dist = [math.hypot(y[0] - self.target[0], y[1] - self.target[1]) - self.d_star for y in pts]
        try:
            phis = [bearing(self.target, y) for y in pts]
        except ValueError:
            return None
        n = len(phis)
        beta = [angle_ccw(phis[k], phis[(k + 1) % n]) for k in range(n)]
        return dist, beta

    def series(self) -> list[tuple[float, list[float], list[float]]]:
        """(t, distance errors, angles) every ``sample_period`` over the span where the
        members of the first and of the last ring have poses."""
        first, last = self.rings[0][1].members, self.rings[-1][1].members
        if not last or any(a not in self.poses for a in {*first, *last}):
            return []
        t0 = max(self.poses[a][0][0] for a in first)
        t1 = min(self.poses[a][-1][0] for a in last)
        out, k = [], 0
        while (t := t0 + k * self.sample_period) <= t1:
            if (s := self.snapshot(t)) is not None:
                out.append((t, *s))
            k += 1
        return out

    def convergence(self, tol: float = 0.01) -> dict[str, float]:
        """First times from which distances stay within tol·D* and angles within tol·2πm/N
        (N: the members of the ring in force)."""
        t_dist = t_angle = math.nan
        for t, dist, beta in self.series():
            m, errors = angle_errors(beta)
            ok_d = max(abs(d) for d in dist) <= tol * self.d_star
            ok_a = max(abs(e) for e in errors) <= tol * TWO_PI * m / self.n
            t_dist = (t if math.isnan(t_dist) else t_dist) if ok_d else math.nan
            t_angle = (t if math.isnan(t_angle) else t_angle) if ok_a else math.nan
        return {"t_distance_s": t_dist, "t_angles_s": t_angle}

    def access_rates(self, t_from: float, t_to: float) -> dict[int, float]:
        span = max(t_to - t_from, 1e-9)
        return {
            i: sum(1 for t in self.accesses.get(i, []) if t_from <= t < t_to) / span
            for i in range(1, self.n + 1)
        }

    def ring_order(self) -> dict[str, Any]:
        """The winding number m (Σβ_i = 2πm) at the first and last sample and the closest two
        vehicles over the run and at its end (None without poses).  A wound ring converges to
        2πm/N, against which :meth:`convergence` measures."""
        keys = "winding_initial winding_final closest_m closest_pair closest_t_s closest_final_m"
        out: dict[str, Any] = dict.fromkeys(keys.split())
        ser = self.series()
        if not ser:
            return out
        out["winding_initial"] = winding_number(ser[0][2])
        out["winding_final"] = winding_number(ser[-1][2])
        best = (math.inf, (0, 0), math.nan)
        final = math.inf
        for t, _, _ in ser:  # every member has a pose at each sample of the series
            members = self.ring_at(t).members
            if len(members) < 2:
                continue
            i, k, final = closest_pair([p for a in members if (p := self._at(a, t))])
            i, k = members[i - 1], members[k - 1]
            if final < best[0]:
                best = (final, (i, k), t)
        out["closest_m"], out["closest_pair"], out["closest_t_s"] = best[0], list(best[1]), best[2]
        out["closest_final_m"] = final
        return out

    def final_errors(self) -> dict[str, list[float]]:
        ser = self.series()
        dist, beta = ser[-1][1:] if ser else ([], [])
        return {"distance_m": dist, "angle_rad": angle_errors(beta)[1] if beta else []}


def angle_errors(beta: list[float]) -> tuple[int, list[float]]:
    """The ring's winding m (Σβ_i = 2πm, at least 1) and each β_i − 2πm/N [rad]."""
    m = round(sum(beta) / TWO_PI) or 1
    return m, [b - TWO_PI * m / len(beta) for b in beta]

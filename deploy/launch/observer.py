"""What a run looked like from outside: poses and agent events in, mission metrics out.

Pure (no Zenoh): the launcher feeds it decoded messages; tests feed it directly.  Angles and
distances are computed from the motion-capture poses, i.e. the world's truth plus whatever
noise the mocap adds, against the configured target.
"""

from __future__ import annotations

import math
from bisect import bisect_left
from dataclasses import dataclass, field
from typing import Any

from agent.core.geometry import TWO_PI, angle_ccw, bearing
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
    _last_pose_t: dict[int, float] = field(default_factory=dict)
    _last_pose_seq: dict[int, int] = field(default_factory=dict)

    def on_pose(self, p: wire.Pose) -> None:
        """Keep one pose per agent every ``sample_period`` (enough for metrics and plots); a
        pose whose ``seq`` is not newer than the last one kept is old (a replay) and dropped."""
        last = self._last_pose_t.get(p.agent, -math.inf)
        if p.seq <= self._last_pose_seq.get(p.agent, -1) or p.t - last < 0.999 * self.sample_period:
            return
        self._last_pose_t[p.agent] = p.t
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

    # ------------------------------------------------------------------ derived
    def _at(self, agent: int, t: float) -> tuple[float, float] | None:
        """The agent's position at t, interpolated between the two kept poses around t (held
        at the first or last one outside them).  The kept poses of different agents need not
        share instants (one per ``sample_period``, counted from each agent's own first pose or
        from its last gap), and at 1.8 rad/s a 25 ms offset is 0.044 rad, 3.5 % of 2π/5:
        comparing the nearest poses instead made angle errors out of sampling phase."""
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
        """The latest time every vehicle has a pose for (None until all have one): the live
        snapshot is taken there, where no vehicle's position has to be extrapolated."""
        if len(self._last_pose_t) < self.n:
            return None
        return min(self._last_pose_t.values())

    def snapshot(self, t: float) -> tuple[list[float], list[float]] | None:
        """(distance errors ‖y_i − x‖ − D*, angles β_i) at time t, or None without poses."""
        ys = [self._at(i, t) for i in range(1, self.n + 1)]
        if any(y is None for y in ys):
            return None
        pts = [y for y in ys if y is not None]
        dist = [math.hypot(y[0] - self.target[0], y[1] - self.target[1]) - self.d_star for y in pts]
        try:
            phis = [bearing(self.target, y) for y in pts]
        except ValueError:
            return None
        beta = [angle_ccw(phis[k], phis[(k + 1) % self.n]) for k in range(self.n)]
        return dist, beta

    def series(self) -> list[tuple[float, list[float], list[float]]]:
        """(t, distance errors, angles) every ``sample_period`` over the common pose span."""
        if len(self.poses) < self.n:
            return []
        t0 = max(ps[0][0] for ps in self.poses.values())
        t1 = min(ps[-1][0] for ps in self.poses.values())
        out = []
        k = 0
        while (t := t0 + k * self.sample_period) <= t1:
            s = self.snapshot(t)
            if s is not None:
                out.append((t, *s))
            k += 1
        return out

    def convergence(self, tol: float = 0.01) -> dict[str, float]:
        """First times from which distances stay within tol·D* and angles within tol·2πm/N."""
        ser = self.series()
        t_dist = t_angle = math.nan
        for t, dist, beta in ser:
            m = round(sum(beta) / TWO_PI) or 1
            target = TWO_PI * m / self.n
            ok_d = max(abs(d) for d in dist) <= tol * self.d_star
            ok_a = max(abs(b - target) for b in beta) <= tol * target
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
        """What became of the ring's order (docs/REPRODUCTION.md, "Off the circle the ring can
        wind"):
        the winding number m (Σβ_i = 2πm) at the first and the last sample, and the closest two
        vehicles over the run and at its end: ``{"winding_initial", "winding_final",
        "closest_m", "closest_pair", "closest_t_s", "closest_final_m"}`` (None without poses).

        An agent that passes its neighbour raises m by one; consensus then drives the angles to
        2πm/N, which :meth:`convergence` and :meth:`final_errors` measure against, so a wound
        ring still "converges" there -- with two vehicles on one point when gcd(m, N) > 1."""
        out: dict[str, Any] = dict.fromkeys(
            ("winding_initial", "winding_final", "closest_m", "closest_pair", "closest_t_s",
             "closest_final_m")
        )
        ser = self.series()
        if not ser:
            return out
        out["winding_initial"] = winding_number(ser[0][2])
        out["winding_final"] = winding_number(ser[-1][2])
        best = (math.inf, (0, 0), math.nan)
        final = math.inf
        for t, _, _ in ser:  # every agent has a pose at each sample of the series
            i, k, final = closest_pair([p for a in range(1, self.n + 1) if (p := self._at(a, t))])
            if final < best[0]:
                best = (final, (i, k), t)
        out["closest_m"], out["closest_pair"], out["closest_t_s"] = best[0], list(best[1]), best[2]
        out["closest_final_m"] = final
        return out

    def final_errors(self) -> dict[str, list[float]]:
        ser = self.series()
        if not ser:
            return {"distance_m": [], "angle_rad": []}
        _, dist, beta = ser[-1]
        m = round(sum(beta) / TWO_PI) or 1
        return {"distance_m": dist, "angle_rad": [b - TWO_PI * m / self.n for b in beta]}

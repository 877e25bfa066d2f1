"""A multicopter's velocity loop with the lag and limits of PX4's (pure), in the three stages
of docs/VEHICLES.md: ``v_sp`` [m/s; world ENU] shaped into ``v_ref``; the PI loop ``a_cmd =
(v_ref - v) / tau + I``; the body ``v_dot = a_cmd + drag (w - v)`` in the wind ``w``.
Fixed-step semi-implicit Euler at the world's rate or finer."""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

from world.numbers import check_number

Vec3 = tuple[float, float, float]
Vec = tuple[float, ...]  # a vector of any dimension

G = 9.80665  # standard gravity [m/s^2]

_MAY_BE_INFINITE = frozenset(
    {"acc_hor", "acc_up", "acc_down", "jerk", "v_max_xy", "v_max_up", "v_max_down"}
)
_MAY_BE_ZERO = frozenset({"ki_xy", "ki_z", "drag"})


@dataclass(frozen=True, slots=True)
class MulticopterParams:
    """The loop's parameters (PX4's defaults); a bad value raises ``ValueError`` naming it."""

    tau_xy: float = 1.0 / 1.8  # horizontal velocity-loop time constant [s] (1 / MPC_XY_VEL_P_ACC)
    tau_z: float = 1.0 / 4.0  # vertical one [s] (1 / MPC_Z_VEL_P_ACC)
    ki_xy: float = 0.4  # horizontal integral gain [1/s^2] (MPC_XY_VEL_I_ACC)
    ki_z: float = 2.0  # vertical integral gain [1/s^2] (MPC_Z_VEL_I_ACC)
    acc_hor: float = 3.0  # horizontal acceleration limit [m/s^2] (MPC_ACC_HOR)
    acc_up: float = 4.0  # upward acceleration limit [m/s^2] (MPC_ACC_UP_MAX)
    acc_down: float = 3.0  # downward acceleration limit [m/s^2] (MPC_ACC_DOWN_MAX)
    jerk: float = 4.0  # jerk limit [m/s^3] (MPC_JERK_AUTO)
    v_max_xy: float = 12.0  # horizontal speed limit [m/s] (MPC_XY_VEL_MAX)
    v_max_up: float = 3.0  # climb rate limit [m/s] (MPC_Z_VEL_MAX_UP)
    v_max_down: float = 1.5  # descent rate limit [m/s] (MPC_Z_VEL_MAX_DN)
    tilt_max_deg: float = 45.0  # tilt limit [deg] (MPC_TILTMAX_AIR)
    drag: float = 0.15  # linear rotor drag [1/s] (EKF2_MCOEF)
    kp_xy: float = 0.95  # horizontal position-loop gain [1/s] (MPC_XY_P)

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            zero, inf = f.name in _MAY_BE_ZERO, f.name in _MAY_BE_INFINITE
            check_number("MulticopterParams", f.name, value, zero=zero, inf=inf)
        if not self.tilt_max_deg < 90.0:
            raise ValueError(
                f"MulticopterParams.tilt_max_deg: expected a number < 90, got {self.tilt_max_deg}"
            )

    @property
    def acc_tilt(self) -> float:
        """Largest horizontal thrust acceleration the tilt limit allows [m/s^2]."""
        return G * math.tan(math.radians(self.tilt_max_deg))


@dataclass(frozen=True, slots=True)
class LoopState:
    """The loop's memory: the shaped reference ``v_ref`` [m/s] and its acceleration ``a_ref``
    [m/s^2], the integrator ``integral`` [m/s^2] and the last thrust acceleration ``a_cmd``
    [m/s^2] (what tilts the vehicle); world ENU."""

    v_ref: Vec3
    a_ref: Vec3 = (0.0, 0.0, 0.0)
    integral: Vec3 = (0.0, 0.0, 0.0)
    a_cmd: Vec3 = (0.0, 0.0, 0.0)


def at_rest(velocity: Vec3) -> LoopState:
    """A settled loop flying ``velocity`` [m/s] (its reference is the velocity itself)."""
    return LoopState(velocity)


def clip_setpoint(v_sp: Vec3, params: MulticopterParams) -> Vec3:
    """``v_sp`` [m/s] within the horizontal and vertical speed limits."""
    x, y = clip_norm((v_sp[0], v_sp[1]), params.v_max_xy)
    z = min(max(v_sp[2], -params.v_max_down), params.v_max_up)
    return (x, y, z)


def advance(
    position: Vec3,
    velocity: Vec3,
    loop: LoopState,
    v_sp: Vec3,
    wind: Vec3,
    dt: float,
    params: MulticopterParams,
) -> tuple[Vec3, Vec3, LoopState]:
    """One step of ``dt`` [s] tracking ``v_sp`` [m/s] in ``wind`` [m/s] (both held over it):
    the new position [m], velocity [m/s] and loop state."""
    target = clip_setpoint(v_sp, params)
    vr, ar = loop.v_ref, loop.a_ref
    (vx, vy), (ax, ay) = _shape(
        (vr[0], vr[1]), (ar[0], ar[1]), (target[0], target[1]), params.acc_hor, params.jerk, dt
    )
    acc_z = params.acc_up if target[2] >= vr[2] else params.acc_down
    (vz,), (az,) = _shape((vr[2],), (ar[2],), (target[2],), acc_z, params.jerk, dt)
    v_ref, a_ref = (vx, vy, vz), (ax, ay, az)

    e = (v_ref[0] - velocity[0], v_ref[1] - velocity[1], v_ref[2] - velocity[2])
    i = loop.integral
    want_xy = (e[0] / params.tau_xy + i[0], e[1] / params.tau_xy + i[1])
    cmd_xy = clip_norm(want_xy, params.acc_tilt)
    want_z = e[2] / params.tau_z + i[2]
    cmd_z = min(max(want_z, -G), G)
    ix, iy, iz = i
    if cmd_xy == want_xy:  # anti-windup: integrate only while unclipped
        ix, iy = ix + params.ki_xy * e[0] * dt, iy + params.ki_xy * e[1] * dt
    if cmd_z == want_z:
        iz += params.ki_z * e[2] * dt
    a_cmd = (cmd_xy[0], cmd_xy[1], cmd_z)

    k = params.drag
    v1 = tuple(velocity[j] + (a_cmd[j] + k * (wind[j] - velocity[j])) * dt for j in range(3))
    p1 = tuple(position[j] + 0.5 * (velocity[j] + v1[j]) * dt for j in range(3))
    return _v3(p1), _v3(v1), LoopState(v_ref, a_ref, (ix, iy, iz), a_cmd)


def _shape(v: Vec, a: Vec, target: Vec, acc: float, jerk: float, dt: float) -> tuple[Vec, Vec]:
    """``(v, a)`` one step on toward ``target`` with ``|a| <= acc`` and ``|a_dot| <= jerk``,
    braking so as not to overshoot (see the module's stage 1)."""
    dv = tuple(t - x for t, x in zip(target, v, strict=True))
    n = math.sqrt(sum(c * c for c in dv))
    if math.isinf(acc) and math.isinf(jerk):
        return target, tuple(0.0 for _ in v)
    if n == 0.0 and not any(a):
        return v, a
    u = tuple(c / n for c in dv) if n > 0.0 else tuple(0.0 for _ in v)
    a_par = sum(ac * uc for ac, uc in zip(a, u, strict=True))
    a_goal = min(acc, _braking_bound(n, a_par, jerk, dt))
    goal = tuple(a_goal * uc for uc in u)
    step = clip_norm(tuple(g - ac for g, ac in zip(goal, a, strict=True)), jerk * dt)
    a1 = clip_norm(tuple(ac + s for ac, s in zip(a, step, strict=True)), acc)
    dv_step = tuple(0.5 * (a0 + a1c) * dt for a0, a1c in zip(a, a1, strict=True))
    along = sum(d * uc for d, uc in zip(dv_step, u, strict=True))
    if n > 0.0 and along >= n:  # arrives within this step: land on the target
        return target, tuple(0.0 for _ in v)
    return tuple(x + d for x, d in zip(v, dv_step, strict=True)), a1


def _braking_bound(n: float, a_par: float, jerk: float, dt: float) -> float:
    """Largest acceleration ``a`` for the next step such that a stop at ``jerk`` from it,
    ``a^2 / (2 jerk)``, fits in what is left of the distance ``n`` [m/s] after the step."""
    if math.isinf(jerk):
        return n / dt if dt > 0 else math.inf
    # a^2 / (2 jerk) + a dt / 2 + (a_par dt / 2 - n) <= 0: the positive root
    rest = n - 0.5 * a_par * dt
    disc = 0.25 * dt * dt + 2.0 * rest / jerk
    if disc <= 0.0:
        return 0.0
    return max(0.0, jerk * (math.sqrt(disc) - 0.5 * dt))


def clip_norm(v: Vec, limit: float) -> Vec:
    """``v`` scaled down to norm ``limit`` if longer."""
    n = math.sqrt(sum(c * c for c in v))
    if n <= limit:
        return v
    return tuple(c * limit / n for c in v)


def _v3(v: Vec) -> Vec3:
    return (v[0], v[1], v[2])

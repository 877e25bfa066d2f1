"""The agent's estimates: target and bearing (9), counterclockwise angle (12), control (8)."""

from __future__ import annotations

from collections.abc import Sequence

from agent.core.geometry import Vec, angle_ccw, bearing, perp, rot
from agent.core.row import CloudRow


def target_estimate(y_meas: Vec, phi_meas: Vec, d_star: float) -> Vec:
    """x̂_i = y_i(t_{i,k}) + D* φ_i(t_{i,k}), eq. (9a)."""
    return (y_meas[0] + d_star * phi_meas[0], y_meas[1] + d_star * phi_meas[1])


def bearing_estimate(x_hat: Vec, y: Vec) -> Vec:
    """φ̂_i(t) = (x̂_i - y_i(t)) / ‖x̂_i - y_i(t)‖, eq. (9b)."""
    return bearing(x_hat, y)


def angle_estimate(phi_hat_i: Vec, row_j: CloudRow, t: float) -> float:
    """β̂_{i,k} = ∠(φ̂_i(τ_{i,k}), rot(φ̂_j(τ_{j,h}), ω_{j,h}(τ_{i,k} - τ_{j,h}))), eq. (12);
    ``row_j`` the neighbour's row (Table I), ``t`` = τ_{i,k}."""
    phi_j_now = rot(row_j.phi_hat, row_j.omega * (t - row_j.tau))
    return angle_ccw(phi_hat_i, phi_j_now)


def angular_speed(kappa: float, alpha: float, beta_hat: float) -> float:
    """ω_{i,k} = κ(α + β̂_{i,k}), eq. (8a) [rad/s]."""
    return kappa * (alpha + beta_hat)


def velocity(d_star: float, omega: float, phi_hat: Vec) -> Vec:
    """u_i(t) = D* ω_{i,k} φ̂_i(t)^⊥, eq. (8b) [m/s]: counterclockwise about x̂ (Section V;
    φ̂ turns counterclockwise at ω, the sign of (10) as printed is a slip)."""
    a, (px, py) = d_star * omega, perp(phi_hat)
    return (a * px, a * py)


def predict_position(
    y: Vec,
    t_y: float,
    commands: Sequence[tuple[float, Vec]],
    t: float,
    max_age: float = 0.5,
) -> Vec:
    """Dead-reckon a pose y measured at t_y to time t along the velocity commands sent since
    [m, m/s, s] ((9a) and (12) need the pose of their instant).  ``commands``: (time sent, u)
    in time order from the one in force at t_y, each held until the next; ages beyond
    ``max_age`` are not extrapolated further."""
    t_end = min(t, t_y + max_age)
    if t_end <= t_y or not commands:
        return y
    x0, x1 = y
    start = t_y
    u = commands[0][1]
    for t_k, u_k in commands[1:]:
        if t_k >= t_end:
            break
        if t_k > start:
            x0 += u[0] * (t_k - start)
            x1 += u[1] * (t_k - start)
            start = t_k
        u = u_k
    x0 += u[0] * (t_end - start)
    x1 += u[1] * (t_end - start)
    return (x0, x1)


def back_reckon(
    y: Vec,
    t_y: float,
    commands: Sequence[tuple[float, Vec]],
    t: float,
    max_age: float = 0.5,
) -> Vec:
    """The position at t <= t_y from a pose y measured at t_y, undoing the velocity commands
    flown in between [m, m/s, s] (``commands`` from the one in force at t or before); spans
    beyond ``max_age`` are not undone further."""
    t0 = max(t, t_y - max_age)
    if t0 >= t_y or not commands:
        return y
    in_force = [k for k, (t_k, _) in enumerate(commands) if t_k <= t0]
    flown = commands[in_force[-1] if in_force else 0 :]
    dx, dy = predict_position((0.0, 0.0), t0, flown, t_y, max_age)
    return (y[0] - dx, y[1] - dy)

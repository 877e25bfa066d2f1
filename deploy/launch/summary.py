"""The run's PNG summary for people without the rerun viewer: trajectories, angles β_i(t)
(eqs. (5)-(6)) and the cloud-access raster, as in the paper's Fig. 4.

Agent i has one colour (:func:`agent_colours`) in every panel, its artists the ``gid``
``agent-<i>``; one figure legend names every agent.  The target (``gid`` ``target``) and the
circle of radius D* about it (``d_star``) are in the trajectory panel.
"""

from __future__ import annotations

import math
from pathlib import Path

import matplotlib
import numpy as np

matplotlib.use("Agg")
import matplotlib.pyplot as plt
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from deploy.base.config import DeployConfig
from deploy.launch.observer import Observer

Rgba = tuple[float, float, float, float]
LEGEND_ROWS = 25  # at most this many agents per column of the figure legend


def agent_gid(i: int) -> str:
    """The ``gid`` of every artist drawn for agent ``i``."""
    return f"agent-{i}"


def agent_colours(n: int) -> dict[int, Rgba]:
    """One colour per agent i = 1..n: matplotlib's ``tab10`` up to 10 agents, ``tab20`` up
    to 20, beyond that ``n`` evenly spaced points of ``turbo`` (distinct, if close for large n;
    unlike a cyclic map its ends, agents 1 and n, differ)."""
    if n < 1:
        raise ValueError(f"fleet.n = {n}: expected at least one agent")
    if n <= 20:
        cmap = plt.get_cmap("tab10" if n <= 10 else "tab20")
        return {i: tuple(cmap(i - 1)) for i in range(1, n + 1)}  # type: ignore[misc]
    cmap = plt.get_cmap("turbo")
    return {i: tuple(cmap((i - 1) / (n - 1))) for i in range(1, n + 1)}  # type: ignore[misc]


def _trajectories(ax: Axes, obs: Observer, cfg: DeployConfig, colours: dict[int, Rgba]) -> None:
    """Each agent's mocap track, a dot at its first pose, a square at its last (both above
    the tracks); the target and the circle of radius D* about it [m, world frame]."""
    (x, y), d_star = (cfg.target.x, cfg.target.y), cfg.fleet.d_star
    for i, c in colours.items():
        if ps := obs.poses.get(i, []):
            gid = agent_gid(i)
            ax.plot([p[1] for p in ps], [p[2] for p in ps], color=c, lw=0.8, gid=gid)
            ax.plot(ps[0][1], ps[0][2], "o", color=c, ms=4, gid=gid, zorder=3)
            ax.plot(ps[-1][1], ps[-1][2], "s", color=c, ms=5, mec="k", mew=0.5, gid=gid, zorder=3)
    ax.plot(x, y, "k*", ms=10, gid="target", label="target", zorder=3)
    a = np.linspace(0.0, 2 * np.pi, 121)
    circle = (x + d_star * np.cos(a), y + d_star * np.sin(a))
    ax.plot(*circle, "k--", lw=0.6, gid="d_star", label=f"D* = {d_star:g} m")
    for marker, ms, label in (("o", 4, "start"), ("s", 5, "end")):  # in the legend only
        ax.plot([], [], marker, color="0.4", ms=ms, label=label)
    ax.legend(fontsize=7, loc="upper right")
    ax.set(aspect="equal", title="trajectories (mocap)", xlabel="x [m]", ylabel="y [m]")


def _angles(ax: Axes, obs: Observer, n: int, colours: dict[int, Rgba]) -> None:
    """β_i(t) [rad] of each agent i on the ring in force (the angle to its successor, eq. (6);
    a gap while it is off the ring) and the target spacing 2π/N_live."""
    ser = obs.series()
    ts = [s[0] for s in ser]
    members = [obs.ring_at(t).members for t in ts]
    for i, c in colours.items():
        if ser:
            beta = [
                s[2][m.index(i)] if i in m else np.nan for s, m in zip(ser, members, strict=True)
            ]
            ax.plot(ts, beta, color=c, lw=1, gid=agent_gid(i))
    if ts:
        ax.step(ts, [2 * np.pi / len(m) for m in members], "k--", lw=1, where="post", label="2π/N")
    else:
        ax.axhline(2 * np.pi / n, color="k", ls="--", lw=1, label="2π/N")
    ax.legend(fontsize=7, loc="upper right")
    ax.set(title="β_i(t)", xlabel="t [s]", ylabel="β_i [rad]")


def _accesses(ax: Axes, obs: Observer, n: int, colours: dict[int, Rgba]) -> None:
    """One tick per cloud access of each agent at its mission time [s] (agents labelled
    every ceil(n / 20))."""
    for i, c in colours.items():
        ts = obs.accesses.get(i, [])
        ax.plot(ts, [i] * len(ts), "|", color=c, ms=8, gid=agent_gid(i))
    ax.set(yticks=range(1, n + 1, math.ceil(n / 20)), ylim=(0.5, n + 0.5))
    ax.set(title="cloud accesses", xlabel="t [s]", ylabel="agent i")


def summary_figure(obs: Observer, cfg: DeployConfig) -> Figure:
    """The three panels and the agents' legend (the caller closes the figure)."""
    n = cfg.fleet.n
    colours = agent_colours(n)
    cols = math.ceil(n / LEGEND_ROWS)
    fig, (ax, ab, ac) = plt.subplots(1, 3, figsize=(14 + 0.8 * cols, 4.4), layout="constrained")
    _trajectories(ax, obs, cfg, colours)
    _angles(ab, obs, n, colours)
    _accesses(ac, obs, n, colours)
    handles = [
        Line2D([], [], color=c, marker="o", ms=4, lw=1.5, label=f"agent {i}")
        for i, c in colours.items()
    ]
    fig.legend(handles=handles, loc="outside right upper", fontsize=7, ncols=cols)
    f = cfg.fleet
    fig.suptitle(f"circumnav run: N={n}, rule {f.rule}, κ={f.kappa}, α={f.alpha}")
    return fig


def plot_summary(obs: Observer, path: Path, cfg: DeployConfig) -> None:
    fig = summary_figure(obs, cfg)
    try:
        fig.savefig(path, dpi=110)
    finally:
        plt.close(fig)

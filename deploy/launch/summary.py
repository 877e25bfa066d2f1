"""The run's PNG summary for people without the rerun viewer: trajectories, angles β_i(t)
and the cloud-access raster, as in the paper's Fig. 4."""

from __future__ import annotations

import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt

from deploy.base.config import DeployConfig
from deploy.launch.observer import Observer


def plot_summary(obs: Observer, path: Path, cfg: DeployConfig) -> None:
    n = cfg.fleet.n
    fig, axes = plt.subplots(1, 3, figsize=(14, 4.2))
    ax = axes[0]
    for i in range(1, n + 1):
        ps = obs.poses.get(i, [])
        if ps:
            ax.plot([p[1] for p in ps], [p[2] for p in ps], lw=0.8, label=str(i))
            ax.plot(ps[0][1], ps[0][2], "o", ms=4)
    ax.plot(cfg.target.x, cfg.target.y, "k*", ms=10)
    circ = [
        (
            cfg.target.x + cfg.fleet.d_star * math.cos(a / 50 * 2 * math.pi),
            cfg.target.y + cfg.fleet.d_star * math.sin(a / 50 * 2 * math.pi),
        )
        for a in range(51)
    ]
    ax.plot([c[0] for c in circ], [c[1] for c in circ], "k--", lw=0.6)
    ax.set_aspect("equal")
    ax.set_title("trajectories (mocap)")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax = axes[1]
    ser = obs.series()
    if ser:
        for k in range(n):
            ax.plot([s[0] for s in ser], [s[2][k] for s in ser], lw=1, label=f"β{k + 1}")
    ax.axhline(2 * math.pi / n, color="k", ls="--", lw=1)
    ax.set_title("β_i(t)")
    ax.set_xlabel("t [s]")
    ax.legend(fontsize=7, ncol=min(n, 5))
    ax = axes[2]
    for i in range(1, n + 1):
        ts = obs.accesses.get(i, [])
        ax.plot(ts, [i] * len(ts), "|", ms=8)
    ax.set_yticks(range(1, n + 1))
    ax.set_title("cloud accesses")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("agent")
    fig.suptitle(
        f"circumnav run: N={n}, rule {cfg.fleet.rule}, κ={cfg.fleet.kappa}, α={cfg.fleet.alpha}"
    )
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)

"""The run's PNG summary for people without the rerun viewer: trajectories, angles β_i(t)
and the cloud-access raster, as in the paper's Fig. 4."""

from __future__ import annotations

from pathlib import Path

import matplotlib
import numpy as np

matplotlib.use("Agg")
import matplotlib.pyplot as plt

from deploy.base.config import DeployConfig
from deploy.launch.observer import Observer


def plot_summary(obs: Observer, path: Path, cfg: DeployConfig) -> None:
    n, (x, y), d_star = cfg.fleet.n, (cfg.target.x, cfg.target.y), cfg.fleet.d_star
    fig, (ax, ab, ac) = plt.subplots(1, 3, figsize=(14, 4.2))
    for i in range(1, n + 1):
        if ps := obs.poses.get(i, []):
            ax.plot([p[1] for p in ps], [p[2] for p in ps], lw=0.8, label=str(i))
            ax.plot(ps[0][1], ps[0][2], "o", ms=4)
    ax.plot(x, y, "k*", ms=10)
    a = np.linspace(0.0, 2 * np.pi, 51)
    ax.plot(x + d_star * np.cos(a), y + d_star * np.sin(a), "k--", lw=0.6)
    ax.set(aspect="equal", title="trajectories (mocap)", xlabel="x [m]", ylabel="y [m]")
    ser = obs.series()
    for k in range(n if ser else 0):
        ab.plot([s[0] for s in ser], [s[2][k] for s in ser], lw=1, label=f"β{k + 1}")
    ab.axhline(2 * np.pi / n, color="k", ls="--", lw=1)
    ab.set(title="β_i(t)", xlabel="t [s]")
    ab.legend(fontsize=7, ncol=min(n, 5))
    for i in range(1, n + 1):
        ts = obs.accesses.get(i, [])
        ac.plot(ts, [i] * len(ts), "|", ms=8)
    ac.set(yticks=range(1, n + 1), title="cloud accesses", xlabel="t [s]", ylabel="agent")
    f = cfg.fleet
    fig.suptitle(f"circumnav run: N={n}, rule {f.rule}, κ={f.kappa}, α={f.alpha}")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)

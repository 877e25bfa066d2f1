"""PNG figures: β_i(t) (the paper's Figs. 2-3), the planar run (Fig. 4), a Pareto plot.

Drawn on matplotlib's Agg canvas directly (no pyplot, no GUI backend), with fixed margins
instead of a layout pass, which would draw every figure twice.
"""

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from world.sim.metrics import RunRecord
from world.sim.reference import Trace


def new_figure(
    size: tuple[float, float],
    cols: int = 1,
    gridspec: dict[str, Any] | None = None,
    **margins: float,
) -> tuple[Figure, Any]:
    """A figure on the Agg canvas, with ``cols`` axes side by side and fixed margins."""
    fig = Figure(figsize=size)
    FigureCanvasAgg(fig)
    fig.subplots_adjust(**({"left": 0.11, "right": 0.97, "bottom": 0.14, "top": 0.9} | margins))
    return fig, fig.subplots(1, cols, gridspec_kw=gridspec)


def _angles(ax: Any, trace: Trace, n: int, beta_target: float, lw: float) -> None:
    for i in range(n):
        ax.plot(trace.t, [b[i] for b in trace.beta], lw=lw, label=f"β{i + 1}")
    ax.axhline(beta_target, color="k", ls="--", lw=1)
    ax.set(xlabel="t [s]")


def plot_angles(
    trace: Trace, n: int, title: str, path: Path, beta_target: float | None = None
) -> None:
    """β_i(t), i = 1..N, with the target 2π/N dashed (Figs. 2 and 3)."""
    fig, ax = new_figure((6.4, 3.6))
    _angles(ax, trace, n, beta_target if beta_target else 2 * math.pi / n, 1.2)
    ax.set(ylabel="β_i [rad]", title=title)
    ax.legend(ncol=min(n, 5), fontsize=8)
    fig.savefig(path, dpi=120)


def plot_planar(trace: Trace, n: int, target: tuple[float, float], path: Path, title: str) -> None:
    """Fig. 4: trajectories, angles β_i(t), cloud access times per agent."""
    fig, axes = new_figure((13, 4), 3, left=0.05, right=0.99, bottom=0.12, top=0.86, wspace=0.25)
    ax = axes[0]
    for i in range(n):
        xs, ys = [p[i][0] for p in trace.pos], [p[i][1] for p in trace.pos]
        ax.plot(xs, ys, lw=0.8)
        ax.plot(xs[0], ys[0], "o", ms=4)
    ax.plot(*target, "k*", ms=10)
    ax.set(aspect="equal", title="trajectories", xlabel="x [m]", ylabel="y [m]")
    _angles(axes[1], trace, n, 2 * math.pi / n, 1.0)
    axes[1].set_title("β_i(t)")
    ax = axes[2]
    for i in range(n):
        ts = [t for t, a in trace.accesses if a == i + 1]
        ax.plot(ts, [i + 1] * len(ts), "|", ms=8)
    ax.set(yticks=range(1, n + 1), title="cloud accesses", xlabel="t [s]", ylabel="agent")
    fig.suptitle(title)
    fig.savefig(path, dpi=120)


def plot_pareto(groups: dict[str, Sequence[RunRecord]], path: Path, title: str) -> None:
    """Convergence time against accesses before convergence, one point per run and rule."""
    fig, ax = new_figure((6.4, 4.4))
    for name, recs in groups.items():
        conv = [r for r in recs if r.converged]
        ax.scatter([r.accesses_before for r in conv], [r.t_c for r in conv], s=10, label=name)
    ax.set(xscale="log", xlabel="cloud accesses before convergence (fleet)", ylabel="t_c [s]")
    ax.set_title(title)
    ax.legend()
    fig.savefig(path, dpi=120)

"""The run's summary.png (deploy.launch.summary): one colour per agent in every panel, a
legend naming every agent, axes with units, the target and the circle of radius D*."""

from __future__ import annotations

import math
from collections.abc import Iterator
from pathlib import Path

import matplotlib.pyplot as plt
import pytest
from matplotlib.axes import Axes
from matplotlib.colors import to_rgba
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from deploy.base import wire
from deploy.base.config import DeployConfig, load_config
from deploy.launch.observer import Observer
from deploy.launch.summary import agent_colours, agent_gid, plot_summary, summary_figure

TARGET = (0.5, -0.25)


def _config(n: int) -> DeployConfig:
    return load_config(None, {"fleet.n": str(n), "target.x": "0.5", "target.y": "-0.25"})


def _flown(n: int) -> Observer:
    """n agents spiralling in onto the circle D* = 1 about TARGET, each accessing the cloud
    every 0.5 s from a staggered start."""
    obs = Observer(n=n, target=TARGET, d_star=1.0, sample_period=0.1)
    for k in range(60):
        t = 0.1 * k
        r = 1.0 + math.exp(-t)
        for i in range(1, n + 1):
            a = 2 * math.pi * (i - 1) / n + 1.5 * t + 0.2 * i * math.exp(-t)
            x, y = TARGET[0] + r * math.cos(a), TARGET[1] + r * math.sin(a)
            obs.on_pose(wire.Pose(i, t, x, y, 1.0, k))
    for i in range(1, n + 1):
        for k in range(10):
            obs.on_event(wire.AgentEvent(i, 0.05 * i + 0.5 * k, "access", ""))
    return obs


@pytest.fixture
def figure(request: pytest.FixtureRequest) -> Iterator[tuple[Figure, int]]:
    n = request.param
    fig = summary_figure(_flown(n), _config(n))
    yield fig, n
    plt.close(fig)


def _agent_artists(ax: Axes, i: int) -> list[Line2D]:
    return [a for a in ax.get_lines() if a.get_gid() == agent_gid(i)]


def _colours(artist: Line2D) -> set[tuple[float, ...]]:
    """The line's colour and, where it draws markers, their face and edge colours (a black
    edge around the end marker is left out: it outlines, it does not identify)."""
    out = {to_rgba(artist.get_color())}
    if artist.get_marker() not in ("None", None, ""):
        out.add(to_rgba(artist.get_markerfacecolor()))
        if artist.get_marker() != "s":
            out.add(to_rgba(artist.get_markeredgecolor()))
    return out


@pytest.mark.parametrize("figure", [3, 5, 12, 30], indirect=True)
def test_each_agent_has_one_colour_in_every_panel(figure):
    fig, n = figure
    panels = fig.axes
    assert len(panels) == 3
    seen = {}
    for i in range(1, n + 1):
        per_panel = [_agent_artists(ax, i) for ax in panels]
        # trajectory, start dot, end marker; β_i(t); the access ticks
        assert [len(p) for p in per_panel] == [3, 1, 1], i
        colours = set().union(*(_colours(a) for p in per_panel for a in p))
        assert len(colours) == 1, (i, colours)
        seen[i] = colours.pop()
    assert len(set(seen.values())) == n  # no two agents share a colour
    assert seen == {i: to_rgba(c) for i, c in agent_colours(n).items()}


@pytest.mark.parametrize("figure", [5, 30], indirect=True)
def test_the_legend_names_every_agent_in_its_colour(figure):
    fig, n = figure
    (legend,) = fig.legends
    assert [t.get_text() for t in legend.get_texts()] == [f"agent {i}" for i in range(1, n + 1)]
    colours = agent_colours(n)
    for i, handle in enumerate(legend.legend_handles, start=1):
        assert to_rgba(handle.get_color()) == to_rgba(colours[i])


@pytest.mark.parametrize("figure", [5], indirect=True)
def test_the_axes_carry_units_and_the_target_and_circle_are_drawn(figure):
    fig, n = figure
    traj, angles, raster = fig.axes
    assert (traj.get_xlabel(), traj.get_ylabel()) == ("x [m]", "y [m]")
    assert (angles.get_xlabel(), angles.get_ylabel()) == ("t [s]", "β_i [rad]")
    assert raster.get_xlabel() == "t [s]" and raster.get_ylabel() == "agent i"
    lines = {a.get_gid(): a for a in traj.get_lines()}
    assert tuple(lines["target"].get_xydata()[0]) == pytest.approx(TARGET)
    circle = lines["d_star"].get_xydata()
    radii = [math.hypot(x - TARGET[0], y - TARGET[1]) for x, y in circle]
    assert radii == pytest.approx([1.0] * len(radii))  # D* = 1 m about the target
    assert {t.get_text() for t in traj.get_legend().get_texts()} >= {"target", "D* = 1 m"}
    (level,) = [a for a in angles.get_lines() if a.get_gid() is None]
    assert level.get_ydata()[0] == pytest.approx(2 * math.pi / n)
    assert list(raster.get_yticks()) == list(range(1, n + 1))


def test_each_agents_curve_is_its_own_beta():
    """β_i is agent i's angle to agent i + 1: the curve coloured as agent i holds it."""
    n = 4
    obs = _flown(n)
    fig = summary_figure(obs, _config(n))
    try:
        ser = obs.series()
        for i in range(1, n + 1):
            (curve,) = _agent_artists(fig.axes[1], i)
            assert list(curve.get_ydata()) == [s[2][i - 1] for s in ser]
    finally:
        plt.close(fig)


def test_a_run_without_poses_still_names_every_agent(tmp_path: Path):
    """An agent that never flew keeps its legend entry; the file is written either way."""
    obs = Observer(n=3, target=TARGET, d_star=1.0)
    out = tmp_path / "summary.png"
    plot_summary(obs, out, _config(3))
    assert out.read_bytes()[:4] == b"\x89PNG"
    fig = summary_figure(obs, _config(3))
    try:
        assert [t.get_text() for t in fig.legends[0].get_texts()] == [
            "agent 1",
            "agent 2",
            "agent 3",
        ]
    finally:
        plt.close(fig)


def test_a_fleet_of_none_is_refused():
    with pytest.raises(ValueError, match=r"fleet\.n = 0"):
        agent_colours(0)


def test_a_ring_change_draws_each_agent_while_it_is_on_the_ring(tmp_path: Path) -> None:
    """Agent 3 leaves the ring at t = 3 s: its β curve stops there, the others go on, and the
    target spacing steps from 2π/5 to 2π/4 (the run's figure is still written)."""
    obs = _flown(5)
    obs.on_ring(3.0, wire.RingState(1, (1, 2, 4, 5)))
    fig = summary_figure(obs, _config(5))
    try:
        angles = fig.axes[1]
        (curve,) = _agent_artists(angles, 3)
        t, beta = curve.get_xdata(), curve.get_ydata()
        assert all(math.isnan(b) for tk, b in zip(t, beta, strict=True) if tk >= 3.0)
        assert any(not math.isnan(b) for tk, b in zip(t, beta, strict=True) if tk < 3.0)
        (four,) = _agent_artists(angles, 4)
        assert not math.isnan(four.get_ydata()[-1])
        (spacing,) = [a for a in angles.get_lines() if a.get_label() == "2π/N"]
        assert spacing.get_ydata()[0] == pytest.approx(2 * math.pi / 5)
        assert spacing.get_ydata()[-1] == pytest.approx(2 * math.pi / 4)
    finally:
        plt.close(fig)
    plot_summary(obs, tmp_path / "summary.png", _config(5))
    assert (tmp_path / "summary.png").stat().st_size > 0

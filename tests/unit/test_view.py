"""``circumnav view RUN``: a run folder's processes' recordings merged (``rerun rrd merge``)
when the merged file is missing, listed by entity path with ``--print`` or without a display,
handed to the rerun viewer with one; a folder with no recording is one line of error."""

from __future__ import annotations

import os
import stat
import sys
from pathlib import Path

import pytest

from deploy import cli
from deploy.base.recording import (
    Recording,
    circle,
    record_access,
    record_measurement,
    record_ring,
    record_vehicle,
)
from deploy.launch import view

pytestmark = pytest.mark.skipif(view.rerun_exe() is None, reason="no rerun executable")

ENTITIES = {  # path -> rows logged by _run_folder
    "/agents/1/x_hat": 2,
    "/agents/1/sight": 2,
    "/agents/1/bearing": 2,
    "/agents/1/circle": 2,
    "/omega/1": 3,
    "/tau_next/1": 3,
    "/interval/1": 3,
    "/beta_hat/1": 2,
    "/events/agent-1": 5,
    "/world/target/circle": 1,
    "/vehicles/1/armed": 3,
    "/vehicles/1/status": 2,
    "/cloud/ring/version": 1,
    "/launcher/supervision": 2,
}


def _run_folder(run: Path) -> Path:
    """A run folder with four processes' parts of one recording, as a flight leaves them."""
    agent = Recording(run, "agent-1", "rid")
    for k, t in enumerate((1.0, 3.0)):
        y = (1.0 + k, 0.0, 1.0)
        record_measurement(agent, 1, t, y, (-1.0, 0.0), (float(k), 0.0), 1.0, 1.0)
    for t, beta in ((1.1, None), (2.0, 1.2), (2.9, 1.25)):
        record_access(agent, 1, t, 0.6, beta, t + 0.8)
    agent.close()
    world = Recording(run, "world", "rid")
    world.static("world/target/circle", "LineStrips3D", [circle((0.0, 0.0), 1.0, 1.0)])
    world.close()
    radio = Recording(run, "radio-r1", "rid")
    record_vehicle(radio, 0.0, 1, False, "POSCTL", True, "waiting", "streaming")
    record_vehicle(radio, 0.5, 1, True, "OFFBOARD", True, "fresh", "ready")
    radio.close()
    cloud = Recording(run, "cloud", "rid")
    record_ring(cloud, 0.0, 0, [1, 2], [], [])
    cloud.close()
    deaths = [{"t": 2.0, "role": "agent-1", "code": -9}]
    view.write_supervision(
        run, "rid", deaths, [{"t": 2.5, "role": "agent-1", "pid": 9, "ready_s": 0.4}]
    )
    return run


def test_no_deaths_write_no_launcher_part(tmp_path):
    view.write_supervision(tmp_path, "rid", [], [])
    assert not (tmp_path / "rrd").exists()


def test_the_parts_are_merged_once_and_every_entity_is_listed(tmp_path, capsys):
    run = _run_folder(tmp_path / "run")
    assert not (run / "recording.rrd").exists()
    assert view.view(run, print_only=True) == 0
    merged = run / "recording.rrd"
    assert merged.stat().st_size > 0  # merged from rrd/*.rrd: the next view opens it as it is
    entities = view.summarize(merged)
    assert {p: e.rows for p, e in entities.items() if p in ENTITIES} == ENTITIES
    assert entities["/agents/1/bearing"].archetypes == {"Arrows3D"}
    assert entities["/agents/1/circle"].archetypes == {"LineStrips3D"}
    assert entities["/world/target/circle"].static
    assert (entities["/omega/1"].t_min, entities["/omega/1"].t_max) == (1.1, 2.9)
    assert (entities["/vehicles/1/armed"].t_min, entities["/vehicles/1/armed"].t_max) == (0.0, 0.5)
    out = capsys.readouterr().out.splitlines()
    assert out[0].startswith(f"{merged}: {len(entities)} entity paths")
    listed = {line.split()[0]: line.split() for line in out[2:]}
    assert set(listed) == set(entities)
    assert listed["/agents/1/x_hat"][1:4] == ["Points3D", "2", "1.00"]
    assert listed["/world/target/circle"][-1] == "static"


def test_the_command_prints_without_a_display_and_opens_the_viewer_with_one(
    tmp_path, capsys, monkeypatch
):
    run = _run_folder(tmp_path / "run")
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    assert cli.main(["view", str(run)]) == 0
    out = capsys.readouterr().out
    assert out.startswith("no display") and "/agents/1/x_hat" in out and "/vehicles/1/armed" in out
    fake = tmp_path / "rerun"  # stands for the viewer: writes down what it was asked to open
    opened = tmp_path / "opened"
    fake.write_text(
        f"#!{sys.executable}\nimport sys\nopen({str(opened)!r}, 'w').write(sys.argv[1])\n"
    )
    fake.chmod(fake.stat().st_mode | stat.S_IEXEC)
    monkeypatch.setattr(view, "rerun_exe", lambda: str(fake))
    assert view.view(run, env={**os.environ, "WAYLAND_DISPLAY": "wayland-0"}) == 0
    assert opened.read_text() == str(run / "recording.rrd")
    assert capsys.readouterr().out == ""


@pytest.mark.parametrize("make", ["missing", "empty", "empty_parts", "a_file"])
def test_a_run_folder_without_a_recording_is_one_line_of_error(tmp_path, capsys, make):
    run = tmp_path / "run"
    if make != "missing":
        run.mkdir()
    if make == "empty_parts":  # a process killed before its first write
        (run / "rrd").mkdir()
        (run / "rrd" / "agent-1.rrd").write_bytes(b"")
        (run / "recording.rrd").write_bytes(b"")
    if make == "a_file":
        run.rmdir()
        run.write_text("not a folder")
    assert cli.main(["view", str(run), "--print"]) == 1
    out, err = capsys.readouterr()
    assert out == "" and len(err.splitlines()) == 1 and str(run) in err
    expected = "no such run folder" if make in ("missing", "a_file") else "no recording"
    assert err.startswith("error: ") and expected in err

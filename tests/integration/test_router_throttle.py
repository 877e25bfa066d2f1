"""The router's pose throttle (``rates.agent_pose_hz``): a real router process with Zenoh's
downsampling on its egress passes every other frame of a 100 Hz stream on the throttled key
and every frame on the others."""

from __future__ import annotations

import itertools
import queue
import time
from pathlib import Path

import pytest
import zenoh

from deploy.base.config import load_config
from deploy.base.ports import free_port
from deploy.base.session import client_config, direct, open_session
from deploy.launch.router import pose_throttles
from deploy.launch.supervise import Supervisor, ready_file

READY_S = 20.0
FRAMES = 200
MOCAP_HZ = 100.0


def test_the_router_passes_every_other_pose_of_a_throttled_key(tmp_path: Path) -> None:
    cfg = load_config(None, {"fleet.n": "2", "rates.agent_pose_hz": "50", "rates.control_hz": "25"})
    (key1, hz), (key2, _) = pose_throttles(cfg)
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    ready = tmp_path / "router.ready"
    with Supervisor(tmp_path / "logs") as sup:
        # only agent 1's key is throttled here: agent 2's stream is the control
        args = ["--listen", endpoint, "--ready-file", str(ready), f"--throttle={key1}={hz}"]
        sup.start("router", ["deploy.launch.router", *args]).wait_ready(ready_file(ready), READY_S)
        got: queue.SimpleQueue[tuple[str, int]] = queue.SimpleQueue()
        with (
            open_session(client_config([endpoint]), 10.0) as mocap,
            open_session(client_config([endpoint]), 10.0) as agent,
        ):

            def on_pose(sample: zenoh.Sample) -> None:
                got.put((str(sample.key_expr), int(sample.payload.to_bytes())))

            subs = [agent.declare_subscriber(k, direct(on_pose)) for k in (key1, key2)]
            pubs = [mocap.declare_publisher(k) for k in (key1, key2)]
            probe = -1  # the subscriptions have reached the router once a probe comes back
            deadline = time.monotonic() + READY_S
            while got.empty() and time.monotonic() < deadline:
                pubs[1].put(str(probe).encode())
                time.sleep(0.05)
            assert not got.empty(), "the subscriber never heard the publisher"
            time.sleep(0.1)  # the throttle's own clock restarts: the probes were on key 2 only
            while not got.empty():
                got.get()
            t0 = time.monotonic()
            for frame in range(FRAMES):  # an absolute 100 Hz schedule, like the mocap's
                for pub in pubs:
                    pub.put(str(frame).encode())
                time.sleep(max(0.0, t0 + (frame + 1) / MOCAP_HZ - time.monotonic()))
            time.sleep(0.3)
            for sub in subs:
                sub.undeclare()
    seen: dict[str, list[int]] = {key1: [], key2: []}
    while not got.empty():
        key, frame = got.get()
        seen[key].append(frame)
    assert seen[key2] == list(range(FRAMES))  # not throttled: every frame, in order
    frames = seen[key1]
    gaps = [b - a for a, b in itertools.pairwise(frames)]
    # every other frame; a frame that a stall of this shared machine delays by more than
    # half a period (5 ms) may make one gap 1 or 3
    assert 0.45 * FRAMES <= len(frames) <= 0.55 * FRAMES, frames
    assert sum(g == 2 for g in gaps) >= 0.9 * len(gaps), gaps


@pytest.mark.small_fleet
def test_circumnav_up_hands_its_router_the_pose_throttles(tmp_path: Path) -> None:
    """With rates.agent_pose_hz = 50, the router ``circumnav up`` starts passes about 50 of
    each vehicle's 100 mocap poses per second to a subscriber (the agents among them)."""
    from deploy.base.security import OBSERVER, router_locator
    from deploy.launch.up import Fleet
    from tests.integration.conftest import fleet_config

    cfg = fleet_config(2, rates__agent_pose_hz="50", rates__control_hz="25")
    got: queue.SimpleQueue[int] = queue.SimpleQueue()
    with (
        Fleet(cfg, tmp_path / "run", recording=False) as fleet,
        open_session(client_config([router_locator(cfg)], (fleet.secrets, OBSERVER)), 10.0) as s,
    ):
        fleet.pump(1.0)
        key = pose_throttles(cfg)[0][0]
        sub = s.declare_subscriber(key, direct(lambda sample: got.put(1)))
        fleet.pump(0.5)
        while not got.empty():
            got.get()
        t0 = time.monotonic()
        fleet.pump(4.0)
        window = time.monotonic() - t0
        sub.undeclare()
        fleet.stop()
    count = 0
    while not got.empty():
        count += got.get()
    assert 45 <= count / window <= 55, count / window


def test_a_router_given_a_bad_config_says_so(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from deploy.launch.router import run

    bad = tmp_path / "fleet.toml"
    bad.write_text("[rates]\nagent_pose_hz = 30\n")
    assert run(["--config", str(bad)]) == 2
    err = capsys.readouterr().err
    assert "rates.agent_pose_hz = 30" in err and "divided by a whole number" in err

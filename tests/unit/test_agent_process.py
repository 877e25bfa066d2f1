"""The agent process's choices from the config (no Zenoh)."""

import itertools
import queue

import pytest

from agent.core.row import CloudRow
from agent.process import ZenohTransport, coalesce_poses, command_lead
from deploy.base import wire
from deploy.base.config import load_config


@pytest.mark.parametrize(
    ("overrides", "lead"),
    [
        ({}, 0.15),  # the default second-order vehicle's velocity lag tau_v
        ({"vehicles.model": "single_integrator"}, 0.0),
        ({"links.mavlink.delay_s": "0.1"}, 0.25),  # radio delay: the fault suite's 100 ms
        ({"links.command.delay_s": "0.02", "links.mavlink.delay_s": "0.03"}, 0.2),
        ({"links.cloud.delay_s": "0.05", "links.mocap.delay_s": "0.01"}, 0.15),  # not on the path
    ],
)
def test_command_lead_covers_the_lag_and_the_delays_a_command_crosses(overrides, lead):
    assert command_lead(load_config(None, overrides)) == pytest.approx(lead, abs=1e-12)


class _Payload:
    def __init__(self, data):
        self._data = data

    def to_bytes(self):
        return self._data


class _Reply:
    def __init__(self, data):
        self.ok = type("Ok", (), {"payload": _Payload(data)})()


class _WorldClock:
    """A session whose world clock runs ``ahead`` [s] of the agent's and answers after ``rtt``."""

    def __init__(self, clock, ahead, rtt, answer=True):
        self.clock, self.ahead, self.rtt, self.answer, self.keys = clock, ahead, rtt, answer, []

    def get(self, key, timeout):
        self.keys.append(key)
        if not self.answer:
            return []
        self.clock.t += self.rtt / 2
        reply = _Reply(wire.encode(wire.ClockReading(self.clock.t + self.ahead)))
        self.clock.t += self.rtt / 2
        return [reply]


class _Clock:
    def __init__(self):
        self.t = 100.0

    def now(self):
        return self.t


def test_sync_clock_finds_the_worlds_offset_from_round_trips():
    from agent.process import sync_clock

    cfg = load_config(None, {})
    clock = _Clock()
    session = _WorldClock(clock, ahead=-0.06, rtt=0.0006)  # the agent runs 60 ms ahead
    est = sync_clock(session, "circumnav/demo", 2, clock, cfg)
    assert est is not None and est.samples == cfg.clock.samples
    assert est.offset == pytest.approx(-0.06, abs=est.error_bound + 1e-12)
    assert set(session.keys) == {wire.clock_key("circumnav/demo", 2)}


def test_sync_clock_without_a_world_gives_up_within_its_budget():
    from agent.process import sync_clock

    clock = _Clock()
    session = _WorldClock(clock, ahead=0.0, rtt=0.0, answer=False)
    assert sync_clock(session, "circumnav/demo", 1, clock, load_config(None, {}), 0.2) is None
    slow = _WorldClock(_Clock(), ahead=0.0, rtt=0.05)  # slower than clock.max_rtt_s = 20 ms
    assert sync_clock(slow, "circumnav/demo", 1, slow.clock, load_config(None, {})) is None


def _pose(seq, agent=1):
    return ("pose", None, wire.Pose(agent, 0.01 * seq, 1.0, 0.0, 0.5, seq))


def _takes(last_seq):  # the shell's rule: agent 1's own poses, newer than the last one used
    return lambda pose: pose.agent == 1 and pose.seq > last_seq


def test_only_the_newest_pose_of_a_batch_is_handled_and_first():
    reply, status = ("reply", 7, None), ("status", None, None)
    batch = [_pose(1), _pose(2), reply, _pose(4), status, _pose(3)]
    kept, skipped = coalesce_poses(batch, _takes(0))
    # the reply and the status keep their order and both see pose 4, the newest there is
    assert kept == [_pose(4), reply, status] and skipped == 3


def test_poses_the_shell_would_drop_stay_for_it_to_count_and_never_displace_the_newest():
    stale, foreign = _pose(0), _pose(10**6, agent=2)  # the rogue's replays in the fault suite
    batch = [_pose(5), foreign, stale, _pose(6), _pose(7)]
    kept, skipped = coalesce_poses(batch, _takes(4))
    assert kept == [_pose(7), foreign, stale] and skipped == 2


def test_a_batch_with_one_usable_pose_or_none_is_left_as_it_is():
    reply = ("reply", 7, None)
    assert coalesce_poses([], _takes(0)) == ([], 0)
    assert coalesce_poses([reply, _pose(1)], _takes(0)) == ([reply, _pose(1)], 0)
    assert coalesce_poses([_pose(3), _pose(2)], _takes(2)) == ([_pose(3), _pose(2)], 0)


class _Session:
    """Just enough of a Zenoh session for ZenohTransport: it keeps what is declared."""

    def __init__(self):
        self.subscribers = {}

    def declare_publisher(self, key):
        return key

    def declare_subscriber(self, key, handler):
        self.subscribers[key] = handler
        return key


class _Sample:
    def __init__(self, data):
        self.payload = _Payload(data)


def test_the_access_channel_hands_replies_on_and_counts_the_undecodable():
    inbox = queue.SimpleQueue()
    session = _Session()
    transport = ZenohTransport(session, wire.prefix("f"), 2, inbox, 0.25, "channel")
    handler = session.subscribers[wire.reply_key(wire.prefix("f"), 2)]
    row = CloudRow(3, 1.0, (1.0, 0.0), 0.5, 1.5)
    for data in (b"junk", wire.encode(wire.CloudReply(7, row)), wire.encode(row)):
        handler.callback(_Sample(data))
    refusal = wire.CloudReply(8, wire.ErrorReply("forbidden", "not yours"))
    handler.callback(_Sample(wire.encode(refusal)))
    assert transport.bad_replies == 2  # the junk, and a row that is not a CloudReply
    assert inbox.get_nowait() == ("reply", 7, row)
    assert inbox.get_nowait() == ("reply", 8, None)  # a refusal reaches the shell as None
    assert inbox.empty()


def test_channel_replies_go_to_the_serving_hook_in_zenohs_callback():
    """With ``serve_reply`` set (the agent's loop sets it), a channel reply is handed over in
    Zenoh's callback itself, not queued for the loop; junk is still counted and dropped."""
    inbox = queue.SimpleQueue()
    session = _Session()
    transport = ZenohTransport(session, wire.prefix("f"), 2, inbox, 0.25, "channel")
    served = []
    transport.serve_reply = lambda req, body: served.append((req, body))
    handler = session.subscribers[wire.reply_key(wire.prefix("f"), 2)]
    ack = wire.WriteAck(2, 1.0, True, "stored")
    handler.callback(_Sample(wire.encode(wire.CloudReply(9, ack))))
    handler.callback(_Sample(b"junk"))
    handler.callback(_Sample(wire.encode(wire.CloudReply(10, wire.ErrorReply("stale", "old")))))
    assert served == [(9, ack), (10, None)]
    assert transport.bad_replies == 1
    assert inbox.empty()


def test_the_tracked_clock_follows_the_world_without_a_jump():
    """An agent whose start-up round trips were slow (offset 4 ms off) reads the world's
    clock in flight; its mission time moves to the world's at the slew rate, never back."""
    from agent.clock_sync import ClockSample, ClockTracker, estimate
    from agent.process import TrackedClock

    class Local:  # the agent's own clock, advanced by the test
        t = 100.0

        def now(self) -> float:
            return self.t

    local = Local()
    start = estimate([ClockSample(99.0, 99.012, 99.016)], max_rtt=0.02)  # 4 ms off
    clock = TrackedClock(local, ClockTracker(start, [], 0.02, 0.002))  # type: ignore[arg-type]
    assert clock.now() == pytest.approx(100.004)
    assert clock.add(ClockSample(100.0, 100.0003, 100.0006))  # the world reads the same clock
    readings = []
    for _ in range(300):
        local.t += 0.01
        readings.append(clock.now())
    assert all(b > a for a, b in itertools.pairwise(readings))
    assert readings[-1] == pytest.approx(local.t, abs=1e-9)  # on the world's clock after 2 s

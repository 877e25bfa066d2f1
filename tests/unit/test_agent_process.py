"""The agent process without a network: its choices from the config, its transport on a fake
session, and its handlers fed through the inbox as Zenoh's callbacks feed it."""

import itertools
from pathlib import Path

import pytest

from agent.core.row import CloudRow
from agent.lead import command_lead
from agent.process import (
    AgentProcess,
    TrackedClock,
    ZenohTransport,
    coalesce_poses,
)
from deploy.base import wire
from deploy.base.config import load_config
from deploy.base.inbox import Inbox
from deploy.base.recording import Recording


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
    assert command_lead(load_config(None, overrides), 1) == pytest.approx(lead, abs=1e-12)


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
    return ("pose", wire.Pose(agent, 0.01 * seq, 1.0, 0.0, 0.5, seq), 0.0)


def _takes(last_seq):  # the shell's rule: agent 1's own poses, newer than the last one used
    return lambda pose: pose.agent == 1 and pose.seq > last_seq


def test_only_the_newest_pose_of_a_batch_is_handled_and_first():
    reply, status = ("reply", _Sample(b""), 0.0), ("status", _Sample(b""), 0.0)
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
    reply = ("reply", None, 0.0)
    assert coalesce_poses([], _takes(0)) == ([], 0)
    assert coalesce_poses([reply, _pose(1)], _takes(0)) == ([reply, _pose(1)], 0)
    assert coalesce_poses([_pose(3), _pose(2)], _takes(2)) == ([_pose(3), _pose(2)], 0)


class _Publisher:
    def __init__(self, key, options):
        self.key, self.options, self.sent, self.undeclared = key, options, [], False

    def put(self, payload):
        self.sent.append(wire.decode(payload))

    def undeclare(self):
        self.undeclared = True


class _Session:
    """Just enough of a Zenoh session for ZenohTransport: what is declared and asked."""

    def __init__(self):
        self.publishers, self.gets = {}, []

    def declare_publisher(self, key, **options):
        self.publishers[key] = _Publisher(key, options)
        return self.publishers[key]

    def get(self, key, handler, **kw):
        self.gets.append((key, handler, kw))


class _Sample:
    def __init__(self, data, kind=None, key=""):
        self.payload = _Payload(data)
        self.kind = kind
        self.key_expr = key


P = wire.prefix("f")


def _transport(inbox=None, **overrides):
    router, direct_link = _Session(), _Session()
    cfg = load_config(None, {"fleet.name": '"f"', **overrides})
    inbox = inbox if inbox is not None else Inbox()
    return ZenohTransport(router, direct_link, cfg, 2, inbox), router, direct_link, inbox


def test_accesses_go_on_the_access_channel_and_commands_to_the_radio_with_the_hot_qos():
    import zenoh

    qos = {"zenoh.runtime": '"pools"', "zenoh.qos.express": "true"}
    transport, router, direct_link, _ = _transport(**qos, **{"zenoh.qos.priority": '"real_time"'})
    row = CloudRow(2, 1.0, (1.0, 0.0), 0.5, 1.5)
    transport.request_row(7, 3)
    transport.write_row(8, row)
    cmd = wire.VelocityCommand(2, 1.0, 0.1, 0.2, 0.0, 5, 0.99)
    transport.publish_command(cmd)
    req = direct_link.publishers[wire.request_key(P, 2)]  # on the cloud's direct link
    assert req.sent == [wire.RowRequest(7, 3), wire.RowUpload(8, row)]
    assert router.publishers[wire.cmd_key(P, 2)].sent == [cmd]
    assert set(direct_link.publishers) == {wire.request_key(P, 2)}
    for pub in (req, router.publishers[wire.cmd_key(P, 2)]):  # the fleet's zenoh.qos
        assert pub.options["express"] is True
        assert pub.options["congestion_control"] == zenoh.CongestionControl.BLOCK
        assert pub.options["priority"] == zenoh.Priority.REAL_TIME
    assert router.publishers[wire.telemetry_key(P, 2)].options == {}  # not a hot stream
    transport.undeclare()
    assert all(p.undeclared for s in (router, direct_link) for p in s.publishers.values())


def test_a_bearing_and_a_clock_reply_are_only_enqueued_by_zenohs_callback():
    transport, router, _, inbox = _transport()
    transport.request_bearing(11, wire.BearingRequest(2, 3.0))
    transport.request_clock(4.0)
    (bearing_key, on_bearing, kw), (clock_key, on_clock, _) = router.gets
    assert bearing_key == wire.bearing_key(P, 2) and clock_key == wire.clock_key(P, 2)
    assert wire.decode(kw["payload"]) == wire.BearingRequest(2, 3.0)
    on_bearing.callback("the bearing's reply")
    on_clock.callback("the clock's reply")
    got = [(kind, item) for kind, item, _ in inbox.drain()]
    assert got == [("bearing", (11, "the bearing's reply")), ("clock", (4.0, "the clock's reply"))]


class _Shell:
    """Records what the process hands it, in the shell's interface."""

    def __init__(self, i=2, on_pose=None):
        self.i, self.calls, self.accesses, self.cloud_busy = i, [], [], False
        self.j = i % 5 + 1  # the default fleet's ring
        self.counters = type("C", (), {"poses": 0})()
        self._on_pose = on_pose
        self.last_seq = -1

    def takes_pose(self, pose, now=float("inf")):
        return pose.agent == self.i and pose.seq > self.last_seq

    def on_pose(self, now, pose):
        self.calls.append(("pose", pose.seq))
        if self._on_pose is not None:
            self._on_pose()

    def on_reply(self, now, req_id, msg):
        self.calls.append(("reply", req_id, msg))

    def on_vehicle(self, now, status):
        self.calls.append(("vehicle", status.agent))

    def on_neighbour_vehicle(self, now, status):
        self.calls.append(("neighbour_vehicle", status.agent))

    def on_neighbour(self, now, alive):
        self.calls.append(("neighbour", alive))

    def on_ring(self, now, ring):
        self.calls.append(("ring", ring))

    def next_wakeup(self, now):
        return now + 1.0

    def tick(self, now):
        self.calls.append(("tick",))

    def metrics(self):
        return {}


class _Transport:
    def __init__(self):
        self.events, self.clock_asks = [], []

    def publish_event(self, msg):
        self.events.append((msg.kind, msg.detail))

    def request_clock(self, sent):
        self.clock_asks.append(sent)


def _process(shell=None, tracked=None):
    cfg = load_config(None, {"fleet.name": '"f"'})
    inbox, transport = Inbox(), _Transport()
    shell = shell or _Shell()
    proc = AgentProcess(
        cfg, shell, transport, inbox, _Clock(), Recording(Path("."), "a", None), tracked
    )
    return proc, shell, transport, inbox


def test_cloud_replies_reach_the_shell_through_the_inbox_and_junk_is_counted():
    proc, shell, _, inbox = _process()
    row = CloudRow(3, 1.0, (1.0, 0.0), 0.5, 1.5)
    on_reply = inbox.sink("reply")
    for data in (
        b"junk",
        wire.encode(wire.CloudReply(7, row)),
        wire.encode(row),
        wire.encode(wire.CloudReply(8, wire.ErrorReply("forbidden", "not yours"))),
    ):
        on_reply(_Sample(data))
    assert shell.calls == []  # nothing reaches the shell in Zenoh's callback
    proc.serve(inbox.drain(), 1.0)
    assert shell.calls == [("reply", 7, row), ("reply", 8, None)]  # a refusal is no answer
    assert proc.bad_replies == 2  # the junk, and a row that is not a CloudReply
    waits = proc.metrics(None)["reply_wait_ms"]  # from Zenoh's callback to the shell
    assert len(proc.reply_waits) == 2 and 0.0 < waits["p50"] <= waits["max"] < 1e3


def test_of_the_poses_waiting_together_the_newest_is_handled_and_junk_is_counted():
    proc, shell, _, inbox = _process()
    on_pose = inbox.sink("pose")
    for seq in (1, 3, 2):
        on_pose(_Sample(wire.encode(wire.Pose(2, 0.01 * seq, 1.0, 0.0, 0.5, seq))))
    on_pose(_Sample(b"junk"))
    proc.serve(inbox.drain(), 1.0)
    assert shell.calls == [("pose", 3)]
    assert proc.superseded == 2 and proc.bad_inputs == 1


def _status(agent, mode="OFFBOARD", t=1.0):
    return wire.encode(wire.VehicleStatus(agent, t, True, mode, True, 0, 0, 0, "fresh", 0.0))


def test_statuses_reach_the_shell_only_when_they_say_something_new():
    proc, shell, transport, inbox = _process()  # agent 2, its neighbour 3
    own, nb = inbox.sink("status", wake=False), inbox.sink("neighbour_status", wake=False)
    for data in (_status(2), _status(2, t=2.0), _status(2, mode="POSCTL"), _status(3)):
        own(_Sample(data))
    nb(_Sample(_status(3)))
    nb(_Sample(_status(3, t=2.0)))
    proc.serve(inbox.drain(), 1.0)
    assert shell.calls == [("vehicle", 2), ("vehicle", 2), ("neighbour_vehicle", 3)]
    assert proc.bad_inputs == 1  # agent 3's status on agent 2's key
    assert {k: f.unchanged for k, f in proc.filters.items()} == {"status": 1, "neighbour_status": 1}
    assert [kind for kind, _ in transport.events] == ["vehicle", "vehicle"]  # mode changed


def test_the_neighbours_liveliness_reaches_the_shell_with_an_event():
    import zenoh

    proc, shell, transport, inbox = _process()
    alive, key = inbox.sink("alive"), wire.alive_key(P, "agent", "3")
    alive(_Sample(b"", zenoh.SampleKind.PUT, key))
    alive(_Sample(b"", zenoh.SampleKind.DELETE, key))
    proc.serve(inbox.drain(), 1.0)
    assert shell.calls == [("neighbour", True), ("neighbour", False)]
    assert transport.events == [("neighbour_joined", "agent 3"), ("neighbour_left", "agent 3")]


def test_a_bearing_reply_reaches_the_shell_as_the_bearing_or_none():
    proc, shell, _, inbox = _process()
    bearing = wire.Bearing(2, 1.0, 0.6, 0.8)
    inbox.put("bearing", (5, _Reply(wire.encode(bearing))))
    inbox.put("bearing", (6, _Reply(b"junk")))
    inbox.put("bearing", (7, type("Err", (), {"ok": None})()))
    proc.serve(inbox.drain(), 1.0)
    assert shell.calls == [("reply", 5, bearing), ("reply", 6, None), ("reply", 7, None)]


def test_the_loop_serves_an_input_ticks_once_and_stops_when_asked():
    inbox_of = {}
    shell = _Shell(on_pose=lambda: inbox_of["box"].request_stop())
    proc, _, _, inbox = _process(shell)
    inbox_of["box"] = inbox
    inbox.sink("pose")(_Sample(wire.encode(wire.Pose(2, 0.5, 1.0, 0.0, 0.5, 1))))
    proc.run()  # returns: the pose asked for the stop
    assert shell.calls == [("pose", 1), ("tick",)]


def test_a_round_trip_in_flight_reaches_the_tracked_clock():
    from agent.clock_sync import ClockTracker

    local = _Clock()
    tracked = TrackedClock(local, ClockTracker(None, [], 0.02, 0.002))
    proc, _, transport, inbox = _process(tracked=tracked)
    proc._next_resync = 0.0  # due
    proc._resync()
    assert transport.clock_asks == [100.0]
    inbox.put("clock", (100.0, _Reply(wire.encode(wire.ClockReading(100.0025)))))
    local.t = 100.001  # received at once: a round trip of 1 ms, the world 2 ms ahead
    proc.serve(inbox.drain(), 1.0)
    tr = tracked.tracker
    assert tr.accepted == 1 and tr.target == pytest.approx(0.002, abs=1e-4)


def test_the_tracked_clock_follows_the_world_without_a_jump():
    """An agent whose start-up round trips were slow (offset 4 ms off) reads the world's
    clock in flight; its mission time moves to the world's at the slew rate, never back."""
    from agent.clock_sync import ClockSample, ClockTracker, estimate

    class Local:  # the agent's own clock, advanced by the test
        t = 100.0

        def now(self) -> float:
            return self.t

    local = Local()
    start = estimate([ClockSample(99.0, 99.012, 99.016)], max_rtt=0.02)  # 4 ms off
    clock = TrackedClock(local, ClockTracker(start, [], 0.02, 0.002))  # type: ignore[arg-type]
    assert clock.now() == pytest.approx(100.004)
    assert clock.tracker.add(
        ClockSample(100.0, 100.0003, 100.0006)
    )  # the world reads the same clock
    readings = []
    for _ in range(300):
        local.t += 0.01
        readings.append(clock.now())
    assert all(b > a for a, b in itertools.pairwise(readings))
    assert readings[-1] == pytest.approx(local.t, abs=1e-9)  # on the world's clock after 2 s


def test_the_ring_reaches_the_shell_pushed_or_in_a_reply_and_the_neighbour_is_followed():
    """A pushed ring and the ring a reply carries go to the shell (the reply's first); junk
    on the ring key is counted; once the shell follows a new neighbour, the old one's
    liveliness is ignored."""
    import zenoh

    from agent.core.membership import Ring

    proc, shell, transport, inbox = _process()
    ring = wire.RingState(1, (1, 2, 4, 5))
    inbox.sink("ring")(_Sample(wire.encode(ring)))
    inbox.sink("ring")(_Sample(b"junk"))
    inbox.sink("reply")(_Sample(wire.encode(wire.CloudReply(4, wire.NoRow(4), ring))))
    proc.serve(inbox.drain(), 1.0)
    want = Ring(1, (1, 2, 4, 5))
    assert shell.calls == [("ring", want), ("ring", want), ("reply", 4, wire.NoRow(4))]
    assert proc.bad_inputs == 1
    shell.calls.clear()
    shell.j = 4
    proc.follow(shell.j)
    alive = inbox.sink("alive")
    alive(_Sample(b"", zenoh.SampleKind.DELETE, wire.alive_key(P, "agent", "3")))  # the old one
    alive(_Sample(b"", zenoh.SampleKind.PUT, wire.alive_key(P, "agent", "4")))
    proc.serve(inbox.drain(), 1.0)
    assert shell.calls == [("neighbour", True)]
    assert transport.events == [("neighbour_joined", "agent 4")]

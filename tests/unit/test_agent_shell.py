"""Agents' shells joined to a fake cloud (the real Table I semantics) and a fake world through
in-memory links, on a virtual clock: the mission works, and faults are survived."""

import heapq
import math

import numpy as np
import pytest

from agent.core.estimates import target_estimate
from agent.core.geometry import TWO_PI, angle_ccw, bearing
from agent.core.params import ControlParams, RuleCParams
from agent.core.row import CloudRow
from agent.process import StatusFilter
from agent.shell import AgentShell
from cloud.table import Reject, RowTable
from deploy.base import wire
from deploy.base.linkmodel import LinkModel, LinkModelConfig
from world.sim.scenario import off_circle_positions

TARGET = (0.0, 0.0)


class FakeNet:
    """World (single integrators, 100 Hz poses), cloud and bearing sensor; every request is
    answered after ``latency`` seconds unless the cloud is ``down``."""

    def __init__(
        self, params, positions, latency=0.002, dt=0.005, pose_noise=0.0, seed=0, pose_every=2
    ):
        self.p = params
        self.pose_every = pose_every  # world steps per pose (2: 100 Hz, the mocap's)
        self.pose_noise = pose_noise  # std of white noise on each pose axis [m]
        self.rng = np.random.default_rng(seed)
        self.dt = dt
        self.latency = latency
        self.y = [list(v) for v in positions]
        self.u = [(0.0, 0.0)] * params.n
        self.table = RowTable(params.n)
        self.queue = []  # (time, seq, agent, req_id, msg)
        self.seq = 0
        self.now = 0.0
        self.k = 0
        self.down = False
        self.bearing_down = False  # the bearing sensor's replies are lost
        self.bearing_latency = None  # [s] the sensor's replies' own delay (None: ``latency``)
        self.log = []  # (time, agent, "bearing" | "row") of every request
        self.shells = []

    def transport(self, i):
        net = self

        class T:
            def _reply(self, req_id, msg):
                if net.down and not isinstance(msg, wire.Bearing):
                    return  # the cloud is down; the bearing sensor is not
                net.seq += 1
                late = net.latency
                if isinstance(msg, wire.Bearing) and net.bearing_latency is not None:
                    late = net.bearing_latency
                heapq.heappush(net.queue, (net.now + late, net.seq, i, req_id, msg))

            def request_bearing(self, req_id, msg):
                net.log.append((net.now, i, "bearing"))
                if net.bearing_down:
                    return
                phi = bearing(TARGET, tuple(net.y[i - 1]))
                self._reply(req_id, wire.Bearing(i, net.now, *phi))

            def request_row(self, req_id, agent):
                net.log.append((net.now, i, "row"))
                row = net.table.get(agent)
                self._reply(req_id, row if row is not None else wire.NoRow(agent))

            def write_row(self, req_id, row):
                res = net.table.apply(row)
                ok = not isinstance(res, Reject)
                self._reply(req_id, wire.WriteAck(i, row.tau, ok, "stored" if ok else res.reason))

            def publish_command(self, cmd):
                net.u[i - 1] = (cmd.vx, cmd.vy)

            def publish_telemetry(self, msg):
                pass

            def publish_event(self, msg):
                pass

        return T()

    def run(self, horizon):
        k = self.k
        while self.now < horizon:
            self.now = round(k * self.dt, 9)
            while self.queue and self.queue[0][0] <= self.now:
                _, _, i, req_id, msg = heapq.heappop(self.queue)
                self.shells[i - 1].on_reply(self.now, req_id, msg)
            if k % self.pose_every == 0:  # 100 Hz mocap by default
                for i, sh in enumerate(self.shells, start=1):
                    x, y = self.y[i - 1]
                    if self.pose_noise > 0.0:
                        nx, ny = self.rng.normal(0.0, self.pose_noise, 2)
                        x, y = x + nx, y + ny
                    sh.on_pose(self.now, wire.Pose(i, self.now, x, y, 1.0, k))
            for sh in self.shells:
                sh.tick(self.now)
            for v, u in zip(self.y, self.u):
                v[0] += u[0] * self.dt
                v[1] += u[1] * self.dt
            k += 1
        self.k = k

    def angles(self):
        phis = [bearing(TARGET, tuple(v)) for v in self.y]
        n = len(phis)
        return [angle_ccw(phis[a], phis[(a + 1) % n]) for a in range(n)]

    def distances(self):
        return [math.hypot(*v) for v in self.y]


class Unreachable:
    """An agent cut off from the fake net: nothing gets in or out."""

    def on_pose(self, *a):
        pass

    def tick(self, *a):
        pass

    def on_reply(self, *a):
        pass


def fleet(rule="B", cloud_link=None, latency=0.002, seed=1, copies=1, min_separation=0.0):
    p = ControlParams(
        n=5, d_star=1.0, kappa=1.0, alpha=0.5, rule=rule, min_separation=min_separation
    )
    pos = off_circle_positions(np.random.default_rng(seed), TARGET, 5, 1.5, 3.0)
    net = FakeNet(p, pos, latency)
    for i in range(1, 6):
        links = None
        if cloud_link is not None:
            links = (
                LinkModel(cloud_link, np.random.default_rng([seed, i, 0])),
                LinkModel(cloud_link, np.random.default_rng([seed, i, 1])),
            )
        net.shells.append(
            AgentShell(
                i,
                p,
                net.transport(i),
                request_timeout=0.25,
                control_period=0.02,
                cloud_link=links,
                request_copies=copies,
            )
        )
    return net


@pytest.mark.parametrize("pose_every", [2, 6, 8])  # 100 Hz mocap; 33 and 25 Hz telemetry
def test_poses_at_a_vehicles_telemetry_rate_hold_the_circle_as_the_mocaps(pose_every):
    """Each command is held until the next pose or the control timer (20 ms), whichever comes
    first, and (8b)'s chord is taken over that hold, measured from the poses: so poses slower
    than the mocap's (a vehicle's own LOCAL_POSITION_NED) leave the radius where it is."""
    net = fleet()
    net.pose_every = pose_every
    net.run(40.0)
    radii = net.distances()
    assert max(abs(r - 1.0) for r in radii) < 0.004, radii


def assert_formation(net, dist_tol=0.02, angle_tol=0.02):
    # first-order vehicles stepped at 5 ms and bearings 2 ms late: D* within 2 %, the angles
    # within 2 % of 2π/N
    assert max(abs(d - 1.0) for d in net.distances()) < dist_tol
    n = len(net.y)
    assert max(abs(b - TWO_PI / n) for b in net.angles()) < angle_tol * TWO_PI / n


@pytest.mark.parametrize("rule", ["A", "B"])
def test_mission_over_in_memory_links(rule):
    net = fleet(rule)
    net.run(40.0)
    assert_formation(net)
    for sh in net.shells:
        assert sh.counters.download_timeouts == 0 and sh.counters.late_replies == 0
        assert sh.core.counters.accesses == len(sh.accesses)
        rtts = sh.metrics()["access_rtts_s"]  # one round trip per access: 4 legs of 2 ms
        done = [r for r in rtts if r is not None]  # the last upload may be unacknowledged
        assert len(rtts) == len(sh.accesses) and len(done) >= len(rtts) - 1
        assert min(done) >= 4 * 0.002 - 1e-9


def test_steady_state_access_rate_is_rule_b_prediction():
    net = fleet("B")
    net.run(50.0)
    predicted = 1.0 * (0.5 + TWO_PI / 5) / (TWO_PI / 5)  # accesses per second per agent
    for sh in net.shells:
        late = [a.t for a in sh.accesses if a.t > 30.0]
        assert len(late) / 20.0 == pytest.approx(predicted, rel=0.05)


def test_cloud_loss_and_delay_are_survived():
    lossy = LinkModelConfig(delay_s=0.05, jitter="uniform", jitter_scale_s=0.02, loss_p=0.2)
    net = fleet("B", cloud_link=lossy)
    errs = []
    for t in range(60, 101):
        net.run(float(t))
        errs.append(max(abs(b - TWO_PI / 5) for b in net.angles()))
    # a lost upload leaves a stale row (old ω) for one request timeout (0.25 s), so the
    # neighbour's β̂ is off by Δω·0.25 s until the retry lands: the formation holds, with noise
    assert max(abs(d - 1.0) for d in net.distances()) < 0.02
    assert sorted(errs)[len(errs) // 2] < 0.05 * TWO_PI / 5
    assert max(errs) < 0.12 * TWO_PI / 5
    assert sum(sh.counters.download_timeouts for sh in net.shells) > 10
    assert sum(sh.counters.upload_retries for sh in net.shells) > 10


def test_requests_are_duplicated_only_after_a_loss_and_the_first_answer_counts():
    net = fleet("B", copies=2)
    net.run(5.0)
    assert sum(sh.counters.copies_sent for sh in net.shells) == 0  # a clean link: no copies
    net.down = True
    net.run(5.5)
    net.down = False
    net.run(8.0)
    sh = net.shells[0]
    assert sh.counters.copies_sent > 0
    assert sh.counters.duplicate_replies > 0 and sh.counters.bad_replies == 0
    # the cloud took each duplicated upload once: the stored row is the last the agent made
    assert net.table.get(1).tau == pytest.approx(sh.core.tau, abs=1e-9)
    net.run(20.0)  # loss_memory (10 s) after the last timeout: single requests again
    before = sh.counters.copies_sent
    net.run(22.0)
    assert sh.counters.copies_sent == before


def test_duplicated_requests_keep_the_ring_from_winding_up_under_loss_and_delay():
    """20 % loss on each leg and 50 +- 20 ms (the fault suite's cloud_loss): with two copies
    after a loss and the separation guard every seed forms with winding 1."""
    lossy = LinkModelConfig(delay_s=0.05, jitter="uniform", jitter_scale_s=0.02, loss_p=0.2)
    formed = []
    for seed in (1, 2, 3, 4):
        net = fleet("B", cloud_link=lossy, seed=seed, copies=2, min_separation=0.15 * TWO_PI / 5)
        net.run(30.0)
        tail = []
        for k in range(10):
            net.run(30.0 + 0.5 * (k + 1))
            tail.append(max(abs(b - TWO_PI / 5) for b in net.angles()))
        formed.append(max(tail) < 0.1 * TWO_PI / 5)
        assert round(sum(net.angles()) / TWO_PI) == 1, f"seed {seed} wound up"
    assert all(formed), formed


def test_bursts_of_lost_requests_do_not_wind_the_ring_up():
    """Gilbert-Elliott bursts on each leg (the fault suite's cloud_burst: good->bad 0.05,
    bad->good 0.25 per message, ~17 % loss in bursts of 4) and 50 +- 20 ms.  Copies of a request
    fall in the same burst, so an agent can be blind for seconds and fly past its neighbour.
    With four copies and the guard's unwrapping of beta_hat (an agent found past its neighbour
    holds until it has passed again) these seeds form with winding 1."""
    bursts = LinkModelConfig(
        delay_s=0.05,
        jitter="uniform",
        jitter_scale_s=0.02,
        p_good_to_bad=0.05,
        p_bad_to_good=0.25,
        loss_in_good=0.0,
        loss_in_bad=1.0,
    )
    for seed in (6, 16, 23):
        net = fleet("B", cloud_link=bursts, seed=seed, copies=4, min_separation=0.15 * TWO_PI / 5)
        net.run(30.0)
        tail = []
        for k in range(10):
            net.run(30.0 + 0.5 * (k + 1))
            tail.append(max(abs(b - TWO_PI / 5) for b in net.angles()))
        assert round(sum(net.angles()) / TWO_PI) == 1, f"seed {seed} wound up"
        assert max(tail) < 0.1 * TWO_PI / 5, (seed, max(tail))
        assert sum(sh.counters.download_timeouts for sh in net.shells) > 10


def _noisy_rate(rule, noise_band):
    """Fleet access rate over 40-60 s with 1 cm of white noise on every pose (seed 1)."""
    p = ControlParams(
        n=5, d_star=1.0, kappa=1.0, alpha=0.5, rule=rule, rule_c=RuleCParams(noise_band=noise_band)
    )
    pos = off_circle_positions(np.random.default_rng(1), TARGET, 5, 1.5, 3.0)
    net = FakeNet(p, pos, pose_noise=0.01, seed=1)
    for i in range(1, 6):
        net.shells.append(
            AgentShell(i, p, net.transport(i), request_timeout=0.25, control_period=0.02)
        )
    net.run(60.0)
    assert round(sum(net.angles()) / TWO_PI) == 1
    assert max(abs(b - TWO_PI / 5) for b in net.angles()) < 0.1 * TWO_PI / 5
    for sh in net.shells:  # each agent learnt its pose noise (1 cm) from its poses
        assert sh.core.pose_noise.std == pytest.approx(0.01, rel=0.15)
    return sum(sum(1 for a in sh.accesses if a.t > 40.0) for sh in net.shells) / 20.0


def test_rule_c_raises_its_dead_band_above_the_pose_noise():
    """With 1 cm of pose noise β̂ is noisy by ~0.014 rad, above Rule C's fixed dead band: the
    rule would never enter it and access faster than Rule B.  The dead band raised to noise_band stds (C5') brings it below Rule B's rate (5.1 Hz)."""
    rate_b = _noisy_rate("B", 0.0)
    assert rate_b == pytest.approx(1.0 * (0.5 + TWO_PI / 5) / (TWO_PI / 5) * 5, rel=0.05)
    assert _noisy_rate("C", 0.0) > 1.5 * rate_b
    assert _noisy_rate("C", RuleCParams().noise_band) < 0.85 * rate_b


def test_cloud_outage_keeps_last_speed_then_recovers():
    net = fleet("B")
    net.run(20.0)
    omegas = [sh.core.omega for sh in net.shells]
    net.down = True
    net.run(24.0)
    assert [sh.core.omega for sh in net.shells] == omegas  # ride it out on the last speed
    assert all(sh.core.counters.timeouts > 0 for sh in net.shells)
    net.down = False
    net.run(50.0)
    assert_formation(net)


def test_rows_in_the_cloud_are_the_last_acknowledged():
    net = fleet("B")
    net.run(10.0)
    for sh in net.shells:
        row = net.table.get(sh.i)
        assert isinstance(row, CloudRow)
        assert row.tau == pytest.approx(sh.core.tau, abs=1e-9)


def _gone_neighbour_run(min_separation):
    """Agent 3 dies at t = 15 s (its vehicle stands still where its radio holds it, 0.3 s
    later); agent 2 is told by liveliness at once; agent 3 is restarted at 25 s and rejoins
    from the cloud."""
    p = ControlParams(n=5, d_star=1.0, kappa=1.0, alpha=0.5, min_separation=min_separation)
    pos = off_circle_positions(np.random.default_rng(1), TARGET, 5, 1.5, 3.0)
    net = FakeNet(p, pos)
    for i in range(1, 6):
        net.shells.append(AgentShell(i, p, net.transport(i), control_period=0.02))
    net.run(15.0)
    alive = net.shells[2]

    net.shells[2] = Unreachable()  # no poses handled, no ticks: the process is gone
    net.shells[1].on_neighbour(net.now, alive=False)
    net.run(net.now + 0.3)  # its radio re-streams the last command until it is 0.3 s stale
    net.u[2] = (0.0, 0.0)
    gaps = []
    while net.now < 25.0:
        net.run(net.now + 0.05)
        gaps.append(net.angles()[1])  # from agent 2 to agent 3's vehicle
    net.shells[2] = AgentShell(3, p, net.transport(3), control_period=0.02)
    net.shells[1].on_neighbour(net.now, alive=True)
    net.run(60.0)
    return net, gaps, alive


def test_follower_stops_behind_a_gone_neighbour_and_the_ring_reforms():
    net, gaps, _ = _gone_neighbour_run(min_separation=0.2)
    # it closes in on the held vehicle but stays beta_min behind it (no overtaking: every
    # gap stays in (0, 2pi/N + ...) and never wraps past 2pi - eps)
    # It plans its access for when beta_hat reaches beta_min = 0.2 and holds there (beta_hat
    # 0.184: one 10 ms pose late at 2.3 rad/s); beta_hat is about its own x_hat, the held row
    # about agent 3's, each a few cm off the target at 15 s, so the physical gap ends some
    # 0.03 rad smaller (0.15): half of beta_min is the margin the guard keeps for that.
    assert min(gaps) > 0.5 * 0.2
    assert max(gaps) < math.pi
    assert net.shells[1].core.counters.neighbour_left == 1
    assert net.shells[1].core.counters.separation_holds > 0
    assert_formation(net, dist_tol=0.05, angle_tol=0.05)  # re-formed with winding 1


def test_without_the_guard_the_follower_flies_through_the_gone_neighbour():
    _, gaps, _ = _gone_neighbour_run(min_separation=0.0)  # the paper's law alone
    assert min(gaps) < 0.05 or max(gaps) > math.pi  # reached it, or passed it (the gap wraps)


def _cut_off_neighbour_run(min_separation):
    """Agent 3 is cut off from the network at t = 15 s for 6 s (a partition): its process lives
    on but hears nothing and reaches nobody, so it cannot tell the cloud; its radio holds its
    vehicle 0.3 s after its last command and says so in the status agent 2 hears (liveliness
    does not notice: Zenoh's lease outlasts the cut)."""
    p = ControlParams(n=5, d_star=1.0, kappa=1.0, alpha=0.5, min_separation=min_separation)
    pos = off_circle_positions(np.random.default_rng(1), TARGET, 5, 1.5, 3.0)
    net = FakeNet(p, pos)
    for i in range(1, 6):
        net.shells.append(AgentShell(i, p, net.transport(i), control_period=0.02))
    net.run(15.0)
    cut_off = net.shells[2]

    def status(stream, since):
        return wire.VehicleStatus(3, net.now, True, "OFFBOARD", True, 0, 0, 0, stream, since)

    net.shells[2] = Unreachable()
    net.run(15.3)  # the radio re-streams the last command until it is 0.3 s stale
    net.u[2] = (0.0, 0.0)
    net.run(15.4)  # the next 10 Hz status
    net.shells[1].on_neighbour_vehicle(net.now, status("holding", 15.3))
    gaps = []
    while net.now < 21.0:
        net.run(net.now + 0.05)
        gaps.append(net.angles()[1])  # from agent 2 to agent 3's vehicle
    net.shells[2] = cut_off  # back: it kept its state and its last omega
    net.shells[1].on_neighbour_vehicle(net.now, status("fresh", net.now))
    net.run(60.0)
    return net, gaps


def test_follower_stops_behind_a_neighbour_cut_off_from_the_network():
    net, gaps = _cut_off_neighbour_run(min_separation=0.2)
    assert min(gaps) > 0.5 * 0.2  # as for the gone neighbour
    assert max(gaps) < math.pi
    follower = net.shells[1].core
    assert follower.counters.neighbour_left == 1 and follower.counters.separation_holds > 0
    assert not follower.neighbour_gone  # agent 3's rows after the cut replaced the held view
    assert_formation(net, dist_tol=0.05, angle_tol=0.05)


def test_without_the_radio_status_the_follower_flies_into_the_cut_off_neighbour():
    _, gaps = _cut_off_neighbour_run(min_separation=0.0)  # the paper's law alone
    assert min(gaps) < 0.05 or max(gaps) > math.pi


def test_the_neighbours_vehicle_status_is_acted_on_only_when_it_changes():
    p = ControlParams(n=5, d_star=1.0, kappa=1.0, alpha=0.5, min_separation=0.2)
    events = []

    class T:
        def __getattr__(self, name):
            return lambda *a: events.append(a[0]) if name == "publish_event" else None

    sh = AgentShell(2, p, T())
    fresh = wire.VehicleStatus(3, 1.0, True, "OFFBOARD", True, 0, 0, 0, "fresh", 0.0)
    held = wire.VehicleStatus(3, 1.1, True, "OFFBOARD", True, 0, 0, 0, "holding", 0.0)
    for st in (fresh, fresh, held, held):
        sh.on_neighbour_vehicle(st.t, st)
    assert sh.core.counters.neighbour_left == 1
    assert [e.kind for e in events] == ["neighbour_held"]
    sh.on_neighbour(1.2, alive=False)  # gone by liveliness too: still one departure
    assert sh.core.counters.neighbour_left == 1
    sh.on_neighbour_vehicle(1.3, fresh)
    assert sh.core.neighbour_gone  # alive again by the radio, not by liveliness: still gone
    assert [e.kind for e in events] == ["neighbour_held", "neighbour_follows"]


def test_a_held_agent_publishes_only_finite_telemetry():
    p = ControlParams(n=5, d_star=1.0, kappa=1.0, alpha=0.5, min_separation=0.2)
    net = FakeNet(p, [(1.0, 0.0), (0.995, 0.0998), (-1.0, 0.0), (0.0, -1.0), (0.5, -0.8)])
    sent = []

    class Recording(type(net.transport(1))):
        def publish_telemetry(self, msg):
            sent.append(wire.encode(msg))  # the wire refuses non-finite numbers

    net.shells = [AgentShell(1, p, Recording(), control_period=0.02)]
    net.shells += [AgentShell(i, p, net.transport(i), control_period=0.02) for i in range(2, 6)]
    net.run(2.0)
    assert net.shells[0].core.counters.separation_holds > 0 and sent


def test_a_vehicle_status_that_stops_following_is_uploaded_as_standing_still():
    net = fleet("B")
    net.run(10.0)
    sh = net.shells[0]
    events = []
    sh.transport.publish_event = events.append
    stopped = wire.VehicleStatus(1, net.now, True, "AUTO_LOITER", False, 0, 0, 0, "fresh", 0.0)
    sh.on_vehicle(net.now, stopped)
    sh.on_vehicle(net.now, stopped)  # a repeat is no change
    net.u[0] = (0.0, 0.0)
    net.run(net.now + 0.3)
    assert [e.kind for e in events if e.kind.startswith("vehicle")] == ["vehicle_held"]
    assert net.table.get(1).omega == 0.0  # the cloud row tells the truth at once
    ok = wire.VehicleStatus(1, net.now, True, "OFFBOARD", True, 0, 0, 0, "fresh", 0.0)
    sh.on_vehicle(net.now, ok)
    net.run(net.now + 0.1)
    assert net.table.get(1).omega > 0.0
    assert [e.kind for e in events if e.kind.startswith("vehicle")][-1] == "vehicle_follows"


@pytest.mark.parametrize("stream", ["holding", "stopped"])
def test_commands_that_do_not_reach_the_radio_count_as_not_following(stream):
    net = fleet("B")
    net.run(10.0)
    sh = net.shells[0]
    held = wire.VehicleStatus(1, net.now, True, "OFFBOARD", True, 0, 0, 0, stream, net.now)
    sh.on_vehicle(net.now, held)
    net.run(net.now + 0.1)
    assert sh.core.vehicle_held and net.table.get(1).omega == 0.0


def test_a_restarted_agent_numbers_its_commands_above_its_predecessor():
    p = ControlParams(n=5)
    sent = []

    class T:
        def __getattr__(self, name):
            return sent.append if name == "publish_command" else (lambda *a: None)

    sh = AgentShell(1, p, T(), cmd_seq_start=10**15)
    sh.on_pose(0.0, wire.Pose(1, 0.0, 1.0, 0.0, 1.0, 0))
    sh.tick(0.0)
    assert sent and sent[0].seq == 10**15 + 1


def _off_circle_six(fresh_bearing, seed=1):
    """N = 6 from seed 1 of the simulator's off-circle draw, the paper's VII-B gains, the
    separation guard on: the exact simulator winds this ring up."""
    n = 6
    p = ControlParams(
        n=n,
        d_star=1.0,
        kappa=0.2,
        alpha=0.4,
        rule="B",
        min_separation=0.15 * 2 * math.pi / n,
        fresh_bearing=fresh_bearing,
    )
    pos = off_circle_positions(np.random.default_rng(seed), TARGET, n, 1.5, 3.0)
    net = FakeNet(p, pos)
    for i in range(1, n + 1):
        net.shells.append(
            AgentShell(i, p, net.transport(i), request_timeout=0.25, control_period=0.02)
        )
    return net


def closest(net):
    return min(math.dist(a, b) for k, a in enumerate(net.y) for b in net.y[k + 1 :])


def test_off_the_circle_a_bearing_measured_at_each_access_keeps_the_ring_in_order():
    # without: an agent passes its neighbour while the estimates of (9a) are off, the winding
    # goes to 2, and consensus drives two vehicles onto one point; with: the rows carry
    # measured bearings, the order holds and the hexagon forms (150 s: the ring formed by then)
    wound = _off_circle_six(fresh_bearing=False)
    wound.run(150.0)
    assert round(sum(wound.angles()) / TWO_PI) == 2 and closest(wound) < 0.05
    net = _off_circle_six(fresh_bearing=True)
    net.run(150.0)
    assert round(sum(net.angles()) / TWO_PI) == 1
    assert_formation(net, dist_tol=0.02, angle_tol=0.02)
    assert closest(net) == pytest.approx(1.0, abs=0.03)  # the hexagon's side is D*


def test_with_fresh_bearings_every_download_waits_for_a_bearing_asked_for_it():
    net = _off_circle_six(fresh_bearing=True)
    net.run(30.0)
    for t, i, kind in net.log:
        if kind != "row" or t == 0.0:
            continue
        asked = [tb for tb, ib, kb in net.log if ib == i and kb == "bearing" and tb <= t]
        # asked when the access fell due, answered 2 ms later, the download on the next tick
        assert asked and t - asked[-1] <= net.latency + 2 * net.dt + 1e-9
    sh = net.shells[0]
    assert sh.counters.bearing_requests >= sh.counters.downloads - 1


@pytest.mark.parametrize("late", [0.1, 0.2])
def test_a_bearing_answered_after_newer_poses_goes_with_the_pose_of_its_instant(late):
    """The sensor measures at the request and its answer comes ``late`` seconds after, ten or
    twenty poses later (a stalled world, a slow link; within the request timeout, 0.25 s).
    (9a) pairs the bearing with the position at the instant it was measured: paired with the
    latest pose instead, x̂ was off by the flight since (about 1.8 m/s x 0.1 s = 0.18 m), and
    the orbit with it."""
    net = fleet("B")
    net.bearing_latency = late
    net.run(40.0)
    for sh in net.shells:
        assert sh.counters.bearings_backdated == sh.core.counters.measurements > 20
        # on the circle (9a) is exact: x̂ is off by the distance error alone
        assert math.hypot(*sh.core.x_hat) < 0.02
    assert_formation(net)


def test_a_lost_bearing_does_not_stop_the_access():
    net = _off_circle_six(fresh_bearing=True)
    net.run(10.0)
    before = [sh.counters.downloads for sh in net.shells]
    net.bearing_down = True
    net.run(25.0)
    for sh, d0 in zip(net.shells, before):
        assert sh.counters.bearing_timeouts > 0
        assert sh.counters.downloads > d0  # it waited one request timeout, then went on


def test_an_agent_waiting_for_t0_or_its_first_bearing_sleeps_between_control_ticks():
    """Until it flies (before t = 0, and after it until its first bearing), the loop's next
    wake-up is its next zero command or a request's deadline, never "now": a telemetry
    deadline that only a flying agent serves kept every agent spinning (a fleet of 20 burnt
    1.8 cores for the first 1.5 s of the mission, and its setpoints were 0.3-0.6 s late)."""
    p = ControlParams(n=5)
    asked = []

    class T:
        def __getattr__(self, name):
            return (lambda *a: asked.append(a)) if name == "request_bearing" else (lambda *a: None)

    sh = AgentShell(1, p, T(), control_period=0.02, start_time=1.0)
    sh.on_pose(0.5, wire.Pose(1, 0.5, 1.0, 0.0, 1.0, 0))
    sh.tick(0.5)
    assert sh.next_wakeup(0.5) == pytest.approx(0.52)  # hovering before t = 0
    sh.on_pose(1.0, wire.Pose(1, 1.0, 1.0, 0.0, 1.0, 1))
    sh.tick(1.0)
    assert asked, "the first bearing is asked for at t = 0"
    assert sh.next_wakeup(1.0) == pytest.approx(1.02)  # no answer yet: the next zero command


def _status_script(net, filtered):
    """Ten statuses a second of each agent's own vehicle and its neighbour's (their counters
    always new), with a hold of agent 3's vehicle from 12 to 13 s and agent 4's link lost
    from 11 to 11.5 s; with ``filtered`` they reach the shells through the agent process's
    :class:`~agent.process.StatusFilter` as in flight. Returns every shell's events."""
    events = {sh.i: [] for sh in net.shells}
    for sh in net.shells:
        sh.transport.publish_event = events[sh.i].append
    filters = {(sh.i, kind): StatusFilter() for sh in net.shells for kind in ("own", "nb")}

    def status(agent, t, k):
        held = agent == 3 and 12.0 <= t < 13.0
        link = not (agent == 4 and 11.0 <= t < 11.5)
        since = 12.0 if held else (13.0 if agent == 3 and t >= 13.0 else 0.0)
        return wire.VehicleStatus(
            agent,
            t,
            True,
            "OFFBOARD",
            link,
            k,
            k // 3,
            k // 10,
            "holding" if held else "fresh",
            since,
        )

    k = 0
    while net.now < 15.0:
        net.run(net.now + 0.1)
        k += 1
        for sh in net.shells:
            j = sh.i % 5 + 1
            own, nb = status(sh.i, net.now, k), status(j, net.now, k)
            if not filtered or filters[(sh.i, "own")].news(own):
                sh.on_vehicle(net.now, own)
            if not filtered or filters[(sh.i, "nb")].news(nb):
                sh.on_neighbour_vehicle(net.now, nb)
    return events, filters


def test_statuses_the_filter_drops_change_nothing_the_shell_does():
    """The agent process drops, before its shell, a status that repeats the last one in
    what the shell decides from; a flight fed every status and one fed only the filtered ones
    end the same, event for event and row for row."""
    runs = []
    for filtered in (False, True):
        net = fleet("B", min_separation=0.2)
        net.run(10.0)
        events, filters = _status_script(net, filtered)
        runs.append((net, events, filters))
    (every, ev_all, _), (some, ev_some, filters) = runs
    assert ev_some == ev_all
    assert any(e.kind == "neighbour_held" for e in ev_all[2])  # the script was acted on
    assert any(e.kind == "vehicle_held" for e in ev_all[4])
    for a, b in zip(every.shells, some.shells, strict=True):
        assert (a.core.tau, a.core.omega, tuple(a.core.x_hat)) == (
            b.core.tau,
            b.core.omega,
            tuple(b.core.x_hat),
        )
        assert every.table.get(a.i) == some.table.get(b.i)
    left_out = sum(f.unchanged for f in filters.values())
    assert left_out > 0.9 * 5 * 10 * 2 * 5  # 5 s, 10/s, two streams, 5 agents: nearly all


def test_a_bearing_measured_before_the_first_pose_after_a_cut_goes_with_that_pose():
    """Agent 3 cut off for 3 s, its vehicle held by its radio where it stood.  When its link
    comes back, its radio's status gets through first and brings its access forward; the
    bearing it asks for first is measured before the first pose after the cut reaches it (the
    mocap stream resumes later).  Paired with the pose before the cut, dead-reckoned along
    commands its vehicle never flew, x̂ and the row it uploads would be far off; paired with
    the pose just after, x̂ is (9a) from where it stands."""
    p = ControlParams(n=5, d_star=1.0, kappa=1.0, alpha=0.5, rule="B", fresh_bearing=True)
    pos = off_circle_positions(np.random.default_rng(1), TARGET, 5, 1.5, 3.0)
    net = FakeNet(p, pos)
    for i in range(1, 6):
        net.shells.append(
            AgentShell(i, p, net.transport(i), request_timeout=0.25, control_period=0.02)
        )
    net.run(20.0)
    cut_off = net.shells[2]
    assert math.hypot(*cut_off.core.x_hat) < 0.02  # formed: x̂ on the target

    class PosesLater:  # the link is back, the mocap stream from t_poses on
        def __init__(self, t_poses):
            self.t_poses = t_poses

        def on_pose(self, now, pose):
            if now >= self.t_poses:
                cut_off.on_pose(now, pose)

        def tick(self, now):
            cut_off.tick(now)

        def on_reply(self, now, req_id, msg):
            cut_off.on_reply(now, req_id, msg)

    net.shells[2] = Unreachable()
    net.run(20.3)  # the radio re-streams the last command until it is 0.3 s stale
    net.u[2] = (0.0, 0.0)
    net.run(23.0)
    held_at = tuple(net.y[2])
    net.bearing_latency = 0.03  # answered after the first poses after the cut
    net.shells[2] = PosesLater(net.now + 0.01)
    cut_off.on_vehicle(
        net.now, wire.VehicleStatus(3, net.now, True, "OFFBOARD", True, 0, 0, 0, "holding", 20.3)
    )
    measured, backdated = cut_off.core.counters.measurements, cut_off.counters.bearings_backdated
    while cut_off.core.counters.measurements == measured and net.now < 23.2:
        net.run(net.now + net.dt)
    assert cut_off.counters.bearings_backdated == backdated + 1  # measured before the pose
    # (9a) from where the vehicle stands: x̂ off by its distance error alone (held 1.1 m out)
    truth = bearing(TARGET, held_at)
    assert math.dist(cut_off.core.x_hat, target_estimate(held_at, truth, 1.0)) < 0.005
    row_before = net.table.get(3)
    while net.table.get(3) == row_before and net.now < 23.3:
        net.run(net.now + net.dt)
    row = net.table.get(3)
    assert row.tau > 23.0 and row.omega == 0.0  # its vehicle is held
    now = bearing(TARGET, tuple(net.y[2]))  # (its radio follows its commands again)
    assert math.acos(min(1.0, row.phi_hat[0] * now[0] + row.phi_hat[1] * now[1])) < 0.02


def test_the_live_ring_re_forms_a_square_when_an_agent_leaves():
    """Agent 3 goes silent at 20 s; the cloud's ring without it reaches the others through
    ``on_ring``: agent 2 follows agent 4 and the four spread to 2π/4 (within 2 %)."""
    from agent.core.membership import Ring

    net = fleet("B")
    net.run(20.0)
    net.shells[2], net.u[2] = Unreachable(), (0.0, 0.0)  # its vehicle stands still
    ring = Ring(1, (1, 2, 4, 5))
    for i in ring.members:
        net.shells[i - 1].on_ring(net.now, ring)
        net.shells[i - 1].on_ring(net.now, Ring(1, (1, 2, 3, 4, 5)))  # same version: ignored
    assert net.shells[1].j == 4 and net.shells[0].core.ring == ring
    net.run(60.0)
    live = [net.y[i - 1] for i in ring.members]
    phis = [bearing(TARGET, tuple(v)) for v in live]
    angles = [angle_ccw(phis[a], phis[(a + 1) % 4]) for a in range(4)]
    assert max(abs(b - TWO_PI / 4) for b in angles) < 0.02 * TWO_PI / 4
    assert max(abs(math.hypot(*v) - 1.0) for v in live) < 0.02

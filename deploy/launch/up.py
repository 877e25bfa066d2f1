"""``circumnav up``: start a whole deployment as real OS processes, watch it, stop it in order,
and leave a run folder.

Start order, each waited for by a readiness probe: router -> cloud -> world -> radio bridges ->
agents; stop order the reverse but radios before the world (they land the vehicles).  Run
folder: ``config.toml``, ``logs/``, ``ready/``, ``metrics/<process>.json``, ``metrics.json``,
``poses.csv``, ``accesses.csv``, ``summary.png``, ``recording.rrd``.
"""

from __future__ import annotations

import contextlib
import json
import math
import queue
import signal
import sys
import time
import uuid
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from deploy.base import wire, zenoh_runtime
from deploy.base.config import ConfigError, DeployConfig, dump_config
from deploy.base.plausibility import omega_max
from deploy.base.security import OBSERVER, insecure_warning, make_credentials, router_locator
from deploy.base.session import client_config, direct, open_session
from deploy.launch.observer import Observer, angle_errors
from deploy.launch.router import pose_throttles
from deploy.launch.supervise import Child, ChildNotReady, Supervisor, deferred_signals, ready_file
from deploy.launch.view import merge_parts, write_supervision
from deploy.launch.watch import Watch

READY_TIMEOUT_S = 30.0
WATCH_S = 0.05  # how often pump() looks at the children [s]


def _flags(**options: object) -> list[str]:
    """``--name value`` for each option that is not None (underscores become dashes)."""
    given = ((f"--{k.replace('_', '-')}", str(v)) for k, v in options.items() if v is not None)
    return [arg for pair in given for arg in pair]


@dataclass(slots=True)
class Fleet:
    """A running deployment.  Use as a context manager: leaving it stops everything."""

    cfg: DeployConfig
    run_dir: Path
    recording: bool = True
    sup: Supervisor = field(init=False)
    epoch: float = field(init=False, default=0.0)
    recording_id: str | None = field(init=False, default=None)
    observer: Observer = field(init=False)
    _session: Any = None
    _inbox: queue.SimpleQueue[Any] = field(default_factory=queue.SimpleQueue)
    _subs: list[Any] = field(default_factory=list)
    usage: dict[str, dict[str, float]] = field(default_factory=dict)
    secrets: Path | None = field(init=False, default=None)  # security: run_dir/secrets
    watch: Watch = field(init=False)  # supervision: restarts, deaths (deploy.launch.watch)
    _next_watch: float = field(init=False, default=0.0)
    ready_at_s: float = field(init=False, default=math.nan)  # mission time all were ready at

    def __post_init__(self) -> None:
        zenoh_runtime.select(self.cfg.zenoh.runtime)  # the launcher's own observer session
        for sub in ("logs", "ready", "metrics"):
            (self.run_dir / sub).mkdir(parents=True, exist_ok=True)
        (self.run_dir / "config.toml").write_text(dump_config(self.cfg))
        self.sup = Supervisor(self.run_dir / "logs")
        self.watch = Watch(
            self.cfg.supervision,
            self.sup.children,
            lambda name, child: ready_file(self.ready_path(name), child),
            self.mission_time,
            self.run_dir / "logs" / "launcher.log",
            READY_TIMEOUT_S,
        )
        self.observer = Observer(
            self.cfg.fleet.n, (self.cfg.target.x, self.cfg.target.y), self.cfg.fleet.d_star
        )

    def __enter__(self) -> Fleet:
        self.sup.__enter__()
        try:
            self.start()
        except BaseException:
            self.close()
            raise
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _common(self, name: str) -> list[str]:
        return _flags(
            config=self.run_dir / "config.toml",
            ready_file=self.ready_path(name),
            epoch=repr(self.epoch),
            run_dir=self.run_dir,
            recording_id=self.recording_id,
            secrets=self.secrets,
        )

    def ready_path(self, name: str) -> Path:
        return self.run_dir / "ready" / f"{name}.json"

    def _start(self, name: str, argv: list[str]) -> Child:
        self.ready_path(name).unlink(missing_ok=True)
        return self.sup.start(name, argv)

    def _wait(self, name: str) -> None:
        child = self.sup.children[name]
        child.wait_ready(ready_file(self.ready_path(name), child), READY_TIMEOUT_S)

    def start(self) -> None:
        """Start every process.  Mission time t = 0 (the epoch every process shares) is set
        far enough ahead that all of them are up by then: agents hover until t = 0, so the
        fleet starts as one, like the simulator."""
        cfg = self.cfg
        self.epoch = time.time() + self.startup_margin()
        self.recording_id = str(uuid.uuid4()) if self.recording else None
        if cfg.zenoh.auth.enabled or cfg.zenoh.tls.enabled:  # security: fresh credentials
            self.secrets = make_credentials(cfg, self.run_dir).dir
        if (warning := insecure_warning(cfg)) is not None:  # off only by an explicit setting
            print(warning, file=sys.stderr, flush=True)
        throttles = [f"--throttle={key}={hz:.6g}" for key, hz in pose_throttles(cfg)]
        flags = _flags(
            listen=router_locator(cfg),
            ready_file=self.ready_path("router"),
            zenoh_runtime=cfg.zenoh.runtime,
            secrets=self.secrets,
        )
        self._start("router", ["deploy.launch.router", *flags, *throttles])
        self._wait("router")
        # in three stages, each started at once: what the next stage connects to is up
        self.start_cloud()  # the cloud and the world need only the router
        self._start("world", ["world", *self._common("world")])
        self._wait("cloud")
        self._wait("world")
        for r in cfg.radios:  # the radios need the world's vehicles, the agents its poses
            name = f"radio-{r.name}"
            self._start(name, ["radio", "--name", r.name, *self._common(name)])
        self._open_observer()
        agents = [f"agent-{i}" for i in range(1, cfg.fleet.n + 1)]
        for i, name in enumerate(agents, start=1):
            self._start(name, ["agent", "--id", str(i), *self._common(name)])
        for r in cfg.radios:
            self._wait_radio(r.name)
        for name in agents:
            self._wait(name)
        if (late := self.mission_time()) > 0:
            print(f"warning: the fleet was ready {late:.1f} s after t = 0", file=sys.stderr)
        self.ready_at_s = late
        while self.mission_time() < 0:
            self.pump(min(0.1, -self.mission_time()))

    def _wait_radio(self, name: str) -> None:
        """Wait for radio ``name``; a vehicle it could not bring up (listed in its ready file,
        also when it gave up) is a configuration error naming the vehicle's key."""
        try:
            self._wait(f"radio-{name}")
        except ChildNotReady:
            if not self._vehicle_failures(name):
                raise
        vs = self.cfg.vehicles
        uris = {v.agent: (f"vehicles.real[{k}].uri", v.uri) for k, v in enumerate(vs.real)}
        for agent, why in self._vehicle_failures(name).items():
            key, value = uris.get(agent, ("vehicles.base_port", vs.base_port + agent - 1))
            raise ConfigError(
                f"{key} = {value!r}: expected a vehicle that answers MAVLink "
                f"(radio {name}, agent {agent}: {why})",
                key,
            )

    def _vehicle_failures(self, name: str) -> dict[int, str]:
        try:
            info = json.loads(self.ready_path(f"radio-{name}").read_text())
        except (OSError, ValueError):
            return {}
        return {int(a): str(why) for a, why in dict(info.get("failures", {})).items()}

    def startup_margin(self) -> float:
        """Seconds from launch to t = 0, for the three stages of :meth:`start`: 0.8 s for the
        router, 1.2 s for the cloud and the world, 0.25 s per radio and agent (started at once,
        they share the CPUs), 1.5 s of slack and, with the recording on, 0.3 s per process that
        imports rerun.  A late fleet only warns."""
        procs = len(self.cfg.radios) + self.cfg.fleet.n
        recording = 0.3 * (2 + procs) if self.recording else 0.0  # all but the router
        return 1.5 + 0.8 + 1.2 + 0.25 * procs + recording

    def start_cloud(self) -> None:
        cfg = self.cfg
        db = Path(cfg.cloud.db)
        qos = cfg.zenoh.qos
        argv = [
            "cloud",
            *_flags(
                fleet=cfg.fleet.name,
                n=cfg.fleet.n,
                db=db if db.is_absolute() else self.run_dir / db,
                connect=router_locator(cfg),
                durability=cfg.cloud.durability,
                zenoh_runtime=cfg.zenoh.runtime,
                epoch=repr(self.epoch),
                access_listen=cfg.cloud_direct or None,
                qos_priority=qos.priority,
                run_dir=self.run_dir,
                recording_id=self.recording_id,
                ready_file=self.ready_path("cloud"),
                secrets=self.secrets,
                max_skew_s=repr(cfg.plausibility.max_skew_s),
                omega_max=repr(omega_max(cfg.fleet.kappa, cfg.fleet.alpha)),
                membership_grace_s=(
                    repr(cfg.membership.grace_s) if cfg.membership.enabled else None
                ),
            ),
            "--qos-express" if qos.express else "--no-qos-express",
        ]
        self._start("cloud", argv)

    def _open_observer(self) -> None:
        """The launcher's own session: poses, events and the ring, queued for :meth:`pump`."""
        p, n, box, obs = self.cfg.key_prefix, self.cfg.fleet.n, self._inbox, self.observer
        security = None if self.secrets is None else (self.secrets, OBSERVER)
        self._session = s = open_session(client_config([router_locator(self.cfg)], security), 10.0)

        def sink(handler: Any, cls: type, pattern: str) -> Any:
            def cb(sample: Any) -> None:
                with contextlib.suppress(wire.WireError):  # junk: dropped
                    msg = wire.decode(sample.payload.to_bytes(), cls)
                    if wire.agent_of_key(str(sample.key_expr), pattern) == msg.agent <= n:
                        box.put((handler, (msg,)))

            return cb

        def ring(sample: Any) -> None:  # stamped on arrival with the mission time
            with contextlib.suppress(wire.WireError):
                msg = wire.decode(sample.payload.to_bytes(), wire.RingState)
                box.put((obs.on_ring, (time.time() - self.epoch, msg)))

        poses, events = wire.pose_key(p, "*"), wire.event_key(p, "*")
        self._subs = [
            s.declare_subscriber(poses, direct(sink(obs.on_pose, wire.Pose, poses))),
            s.declare_subscriber(events, direct(sink(obs.on_event, wire.AgentEvent, events))),
            s.declare_subscriber(wire.ring_key(p), direct(ring)),
        ]
        s.get(wire.ring_key(p), direct(lambda r: r.ok is not None and ring(r.ok)), timeout=2.0)

    def pump(self, duration: float) -> None:
        """Feed what arrived to the observer for ``duration`` seconds; every ``WATCH_S`` the
        children are looked at (:meth:`Watch.poll`: restarts are scheduled, never waited for)."""
        end = time.monotonic() + duration
        while (now := time.monotonic()) < end:
            if now >= self._next_watch:
                self._next_watch = now + WATCH_S
                self.watch.poll()
            with contextlib.suppress(queue.Empty):
                handler, args = self._inbox.get(timeout=min(end - now, WATCH_S))
                handler(*args)

    def mission_time(self) -> float:
        return time.time() - self.epoch

    def sample_usage(self) -> None:
        for name, child in self.sup.children.items():
            if child.alive():
                try:
                    u = child.resource_usage()
                except Exception:
                    continue
                rec = self.usage.setdefault(name, {"cpu_s": 0.0, "rss_max_bytes": 0})
                rec["cpu_s"] = max(rec["cpu_s"], u.cpu_s)
                rec["rss_max_bytes"] = max(rec["rss_max_bytes"], u.rss_bytes)

    def progress_line(self) -> str:
        t = self.mission_time()
        common = self.observer.common_time()
        snap = None if common is None else self.observer.snapshot(min(t, common))
        acc = sum(len(v) for v in self.observer.accesses.values())
        rate = sum(self.observer.access_rates(t - 5.0, t).values())
        if snap is None:
            return f"t = {t:6.1f} s  waiting for poses  accesses {acc}" + self.watch.summary()
        dist, beta = snap
        m, errors = angle_errors(beta)
        wound = f"  RING WOUND (m = {m}: angles to 2pi*{m}/N)" if m != 1 else ""
        ring = self.observer.rings[-1][1]
        if ring.version > 0:  # the live ring: N = its members
            wound += f"  ring v{ring.version}: {list(ring.members)} of {self.cfg.fleet.n}"
        return (
            f"t = {t:6.1f} s  max|dist-D*| = {max(abs(d) for d in dist):.3f} m  "
            f"max|beta-2pi*m/N| = {max(abs(e) for e in errors):.3f} rad  "
            f"access rate {rate:5.2f} Hz (fleet, last 5 s)  accesses {acc}{wound}"
            + self.watch.summary()
        )

    def stop(self) -> dict[str, int | None]:
        """Stop in order: agents, radios, world, cloud, router; their exit codes."""
        self.watch.stopping = True
        self.sample_usage()
        order = [f"agent-{i}" for i in range(1, self.cfg.fleet.n + 1)]
        order += [f"radio-{r.name}" for r in self.cfg.radios] + ["world", "cloud", "router"]
        if self._session is not None:
            self.pump(0.2)
        return self.sup.stop_all([o for o in order if o in self.sup.children])

    def close(self) -> None:
        try:
            if self._session is not None:
                for s in self._subs:
                    s.undeclare()
                self._session.close()
                self._session = None
        finally:
            self.sup.close()

    def metrics(self, exit_codes: dict[str, int | None] | None = None) -> dict[str, Any]:
        obs, f = self.observer, self.cfg.fleet
        conv = obs.convergence()
        t_end, t_c = self.mission_time(), conv["t_angles_s"]
        beta_star = 2 * math.pi / f.n
        per_process: dict[str, Any] = {}
        for path in sorted((self.run_dir / "metrics").glob("*.json")):
            try:
                per_process[path.stem] = json.loads(path.read_text())
            except (OSError, json.JSONDecodeError):
                per_process[path.stem] = {"error": "unreadable"}
        t0 = min((v[0] for v in obs.accesses.values() if v), default=0.0)
        agents = range(1, f.n + 1)
        return {
            "fleet": {k: getattr(f, k) for k in ("n", "rule", "kappa", "alpha", "d_star")},
            "duration_s": t_end,
            "convergence": conv,
            "final_errors": obs.final_errors(),
            "ring": obs.ring_order(),
            "ring_history": obs.ring_history(),
            "accesses": {i: len(obs.accesses.get(i, [])) for i in agents},
            "measurements": {i: len(obs.measurements.get(i, [])) for i in agents},
            "access_rate_hz": obs.access_rates(t0, t_end),
            "access_rate_after_convergence_hz": (
                obs.access_rates(t_c, t_end) if not math.isnan(t_c) else None
            ),
            "rule_b_steady_rate_hz": f.kappa * (f.alpha + beta_star) / beta_star,
            "timeouts": obs.timeouts,
            "processes": per_process,
            "resources": self.usage,
            "exit_codes": exit_codes or {},
            "supervision": self.watch.as_dict(),
            "ready_at_s": self.ready_at_s,
        }

    def write_results(self, exit_codes: dict[str, int | None] | None = None) -> dict[str, Any]:
        """metrics.json, poses.csv, accesses.csv, summary.png and the merged recording."""
        m = self.metrics(exit_codes)
        poses = (
            f"{t:.4f},{i},{x:.5f},{y:.5f}\n"
            for i, ps in sorted(self.observer.poses.items())
            for t, x, y in ps
        )
        (self.run_dir / "poses.csv").write_text("t,agent,x,y\n" + "".join(poses))
        events = (f"{t:.4f},{i}\n" for i, ts in sorted(self.observer.accesses.items()) for t in ts)
        (self.run_dir / "accesses.csv").write_text("t,agent\n" + "".join(events))
        (self.run_dir / "metrics.json").write_text(json.dumps(m, indent=2, default=str))
        from deploy.launch.summary import plot_summary

        plot_summary(self.observer, self.run_dir / "summary.png", self.cfg)
        if (rid := self.recording_id) is not None:  # the launcher's part, then all merged
            write_supervision(self.run_dir, rid, self.watch.deaths, self.watch.restarts)
            merge_parts(self.run_dir)
        return m


def _say(text: str, err: bool = False) -> None:
    """Print, unless the terminal is gone (a SIGHUP's closed terminal: the run still ends and
    writes its folder)."""
    with contextlib.suppress(OSError, ValueError):
        print(text, file=sys.stderr if err else sys.stdout, flush=True)


def _fly(fleet: Fleet, dur: float, progress: bool, stop: list[int]) -> None:
    """Pump the fleet for ``dur`` seconds, a progress line a second, until a stop signal or
    a role that could not be brought back."""
    fleet.watch.echo = _say
    end = time.monotonic() + dur
    next_line = time.monotonic() + 1.0
    while (now := time.monotonic()) < end and not stop and fleet.watch.failed is None:
        fleet.pump(min(0.25, end - now))
        if time.monotonic() >= next_line:
            next_line += 1.0
            fleet.sample_usage()
            if progress:
                _say(fleet.progress_line())
    if stop:
        _say(f"{signal.Signals(stop[0]).name}: stopping the fleet")


def run_up(
    cfg: DeployConfig,
    out_dir: Path,
    duration: float | None,
    progress: bool = True,
    recording: bool = True,
) -> dict[str, Any]:
    """The body of ``circumnav up``: returns the mission metrics (``supervision.failed``:
    why a role could not be kept running, which ends the run early)."""
    run_dir = out_dir / f"{time.strftime('%Y%m%d-%H%M%S')}-{cfg.fleet.name}"
    dur = duration if duration is not None else cfg.run.duration_s
    print(f"run folder: {run_dir}")
    # a stop signal ends the flight at its next look, so the run folder is written whole
    with Fleet(cfg, run_dir, recording=recording) as fleet, deferred_signals() as stop:
        _say(
            f"all processes ready ({len(fleet.sup.children)}); running for {dur:.0f} s "
            "(Ctrl-C stops early)"
        )
        try:
            _fly(fleet, dur, progress, stop)
        finally:
            codes = fleet.stop()
        m = fleet.write_results(codes)
    conv = m["convergence"]
    _say(
        f"done: angles {_since(conv['t_angles_s'])}, distances {_since(conv['t_distance_s'])} "
        f"(within 1 %); results in {run_dir}"
    )
    ring = m["ring"]
    if ring["winding_initial"] is not None and ring["winding_final"] != ring["winding_initial"]:
        i, k = ring["closest_pair"]
        _say(
            f"warning: the ring's winding went {ring['winding_initial']} -> {ring['winding_final']}"
            f" (angles to 2π·{ring['winding_final']}/N); vehicles {i} and {k} came within "
            f"{ring['closest_m']:.3f} m of each other (docs/REPRODUCTION.md)"
        )
    if m["supervision"]["failed"]:
        _say(f"error: {m['supervision']['failed']}", err=True)
    return m


def _since(t: float | None) -> str:
    """``converged from t = 20.7 s``, or that it had not by the end of the run."""
    if t is None or not math.isfinite(t):
        return "not converged by the end"
    return f"converged from t = {t:.1f} s"

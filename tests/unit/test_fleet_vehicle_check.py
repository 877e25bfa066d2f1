"""The launcher turns a radio's vehicle failures into a configuration error naming the key."""

import json

import pytest

from deploy.base.config import ConfigError, load_config
from deploy.launch.supervise import ChildNotReady
from deploy.launch.up import Fleet

REAL = '[{agent = 2, uri = "udpout:10.0.0.7:14550"}]'


@pytest.fixture
def fleet(tmp_path, monkeypatch):
    def make(failures, waits=None, overrides=None):
        # the process side (a real radio giving up) is tested by the fault suite
        monkeypatch.setattr(Fleet, "_wait", lambda self, name: (waits or (lambda n: None))(name))
        return _fleet(tmp_path, failures, overrides)

    return make


def _fleet(tmp_path, failures, overrides):
    f = Fleet(load_config(None, overrides or {}), tmp_path / "run", recording=False)
    (f.run_dir / "ready" / "radio-radio0.json").write_text(
        json.dumps({"role": "radio", "ready": [], "failures": failures})
    )
    return f


def test_a_silent_real_vehicle_names_its_uri(fleet):
    f = fleet({"2": "DO_SET_MODE: no ACK after 6 attempts"}, overrides={"vehicles.real": REAL})
    with pytest.raises(
        ConfigError,
        match=r"vehicles\.real\[0\]\.uri = 'udpout:10\.0\.0\.7:14550': "
        r"expected a vehicle that answers MAVLink",
    ) as exc:
        f._wait_radio("radio0")
    assert exc.value.key == "vehicles.real[0].uri" and "agent 2: DO_SET_MODE" in str(exc.value)


def test_a_silent_emulated_vehicle_names_its_port(fleet):
    f = fleet({"3": "not ready (connecting)"})
    with pytest.raises(ConfigError, match=r"vehicles\.base_port = 14542"):
        f._wait_radio("radio0")


def test_a_radio_that_gave_up_is_still_named(fleet):
    def exited(name):
        raise ChildNotReady(f"{name} exited with code 1 before it was ready")

    f = fleet({"1": "no HEARTBEAT"}, waits=exited)
    with pytest.raises(ConfigError, match=r"vehicles\.base_port = 14540"):
        f._wait_radio("radio0")


def test_no_failures_no_error_and_other_exits_propagate(fleet):
    fleet({})._wait_radio("radio0")

    def exited(name):
        raise ChildNotReady("boom")

    with pytest.raises(ChildNotReady):
        fleet({}, waits=exited)._wait_radio("radio0")

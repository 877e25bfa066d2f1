"""``zenoh.runtime``: each process chooses Zenoh's threads once, before its first session; a
user's ZENOH_RUNTIME wins, and the value a process set for itself is not passed on."""

import json
import os
import subprocess
import sys

import pytest

from deploy.base import zenoh_runtime
from deploy.base.config import ConfigError, load_config

PROBE = """
import json, os, queue, socket, sys
from deploy.base import zenoh_runtime
from deploy.base.session import client_config, direct, open_session
import zenoh
shape = sys.argv[1]
got = [zenoh_runtime.select(shape), zenoh_runtime.select("pools")]  # the second is ignored
with socket.socket() as s:
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
conf = zenoh.Config()
conf.insert_json5("mode", json.dumps("router"))
conf.insert_json5("listen/endpoints", json.dumps([f"tcp/127.0.0.1:{port}"]))
conf.insert_json5("scouting/multicast/enabled", "false")
box = queue.SimpleQueue()
with open_session(conf, 5.0) as router, open_session(client_config([f"tcp/127.0.0.1:{port}"]), 5.0) as c:
    sub = router.declare_subscriber("probe/x", direct(lambda sample: box.put(1)))
    pub = c.declare_publisher("probe/x")
    for _ in range(100):  # traffic both ways starts every runtime Zenoh uses
        pub.put(b"x")
        try:
            box.get(timeout=0.05)
            break
        except queue.Empty:
            pass
    names = sorted(open(f"/proc/self/task/{t}/comm").read().strip()
                   for t in os.listdir("/proc/self/task"))
child = zenoh_runtime.child_environ(os.environ).get("ZENOH_RUNTIME")
print(json.dumps({"got": got, "threads": names, "child": child}))
"""


def _probe(shape: str, env_value: str | None = None) -> dict:
    env = {k: v for k, v in os.environ.items() if k != "ZENOH_RUNTIME"}
    if env_value is not None:
        env["ZENOH_RUNTIME"] = env_value
    out = subprocess.run(
        [sys.executable, "-c", PROBE, shape],
        env=env,
        capture_output=True,
        text=True,
        timeout=60,
        check=True,
    )
    return json.loads(out.stdout.strip().splitlines()[-1])


def _zenoh_threads(names: list[str]) -> list[str]:
    return [n for n in names if n.split("-")[0] in ("app", "acc", "tx", "rx", "net")]


def test_single_puts_all_of_zenoh_on_one_thread_and_is_not_inherited():
    r = _probe("single")
    assert r["got"] == ["single", "single"]  # chosen once: a later choice cannot apply
    # all on "app": its worker, plus the threads tokio adds while a call blocks in place
    zenoh_threads = _zenoh_threads(r["threads"])
    assert "app-0" in zenoh_threads and all(n.startswith("app-") for n in zenoh_threads), r[
        "threads"
    ]
    assert r["child"] is None  # children apply their own zenoh.runtime


def test_pools_keeps_zenohs_own_threads():
    r = _probe("pools")
    assert r["got"] == ["pools", "pools"]
    assert {"acc-0", "app-0", "rx-0", "tx-0"} <= set(r["threads"]), r["threads"]


def test_a_users_zenoh_runtime_wins_and_is_passed_on():
    mine = "(rx: (worker_threads: 1))"
    r = _probe("single", env_value=mine)
    assert r["got"] == ["environment", "environment"]
    assert {"acc-0", "rx-0", "tx-0"} <= set(r["threads"])  # the user's setting applied
    assert r["child"] == mine


def test_an_unknown_shape_names_the_key_the_value_and_the_choices():
    with pytest.raises(ValueError, match=r"zenoh.runtime = 'many': expected one of 'single'"):
        zenoh_runtime.select("many")


def test_the_config_key_defaults_to_single_and_rejects_other_values():
    assert load_config(None, {}).zenoh.runtime == "single"
    assert load_config(None, {"zenoh.runtime": "pools"}).zenoh.runtime == "pools"
    with pytest.raises(ConfigError, match=r"zenoh\.runtime"):
        load_config(None, {"zenoh.runtime": "threads"})

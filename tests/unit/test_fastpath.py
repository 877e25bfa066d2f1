"""The fast path's parts on real sockets: the agent's inbox that wakes for a datagram or a
callback's item, the address book and the advertiser, and the config's refusals."""

from __future__ import annotations

import socket
import threading
import time
from types import SimpleNamespace

import pytest

from agent.core.row import CloudRow
from agent.inbox import FastInbox
from deploy.base import fastpath, wire
from deploy.base.config import load_config
from deploy.base.typed_config import ConfigError


@pytest.fixture
def inbox():
    sock = fastpath.bind("127.0.0.1")
    box = FastInbox(sock)
    yield box, fastpath.address_of(sock)
    box.close()
    sock.close()


def test_a_datagram_wakes_the_loop_and_is_decoded(inbox):
    box, addr = inbox
    pose = wire.Pose(3, 1.25, 0.5, -0.5, 1.0, 125)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as tx:
        threading.Timer(0.05, lambda: tx.sendto(wire.encode(pose), (addr.host, addr.port))).start()
        t0 = time.monotonic()
        batch = box.wait(5.0, 256)
        waited = time.monotonic() - t0
        if not batch:  # woke on the datagram's arrival, read it right after
            batch = box.wait(1.0, 256)
    assert batch == [("pose", None, pose)] and box.poses == 1
    assert waited < 4.0  # it did not sleep out its timeout


def test_a_callbacks_item_wakes_the_loop_too(inbox):
    box, _ = inbox
    threading.Timer(0.05, lambda: box.put(("status", None, "s"))).start()
    t0 = time.monotonic()
    batch = box.wait(5.0, 256)
    assert batch == [("status", None, "s")] and time.monotonic() - t0 < 4.0


def test_the_clouds_replies_come_in_as_replies(inbox):
    box, addr = inbox
    row = CloudRow(2, 1.0, (0.0, 1.0), 0.5, 1.5)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as tx:
        tx.sendto(wire.encode(wire.CloudReply(7, row)), (addr.host, addr.port))
        refusal = wire.CloudReply(8, wire.ErrorReply("forbidden", "not yours"))
        tx.sendto(wire.encode(refusal), (addr.host, addr.port))
        deadline = time.monotonic() + 5.0
        got: list = []
        while len(got) < 2 and time.monotonic() < deadline:
            got += box.wait(0.5, 256)
    # a refusal reaches the shell as no answer, as on Zenoh (ZenohTransport._on_reply)
    assert got == [("reply", 7, row), ("reply", 8, None)]
    assert box.replies == 2 and box.poses == 0 and box.bad == 0


def test_junk_is_counted_and_the_timeout_holds(inbox):
    box, addr = inbox
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as tx:
        tx.sendto(b"\x00junk", (addr.host, addr.port))
        tx.sendto(wire.encode(wire.ClockReading(1.0)), (addr.host, addr.port))  # not a Pose
        deadline = time.monotonic() + 5.0
        got: list = []
        while len(got) < 2 and time.monotonic() < deadline:
            got += box.wait(0.5, 256)
    assert got == [("bad", None, None)] * 2 and box.bad == 2
    t0 = time.monotonic()
    assert box.wait(0.05, 256) == []
    assert 0.04 <= time.monotonic() - t0 < 2.0


def test_datagrams_beyond_the_batch_limit_wait_for_the_next_turn(inbox):
    box, addr = inbox
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as tx:
        for k in range(5):
            tx.sendto(wire.encode(wire.Pose(1, k, 0.0, 0.0, 1.0, k + 1)), (addr.host, addr.port))
    time.sleep(0.05)  # loopback delivery is immediate; the socket holds all five
    first = box.wait(1.0, 3)
    rest = box.wait(1.0, 256)
    assert [m.seq for _, _, m in first] == [1, 2, 3] and [m.seq for _, _, m in rest] == [4, 5]


def _sample(key: str, payload: bytes) -> SimpleNamespace:
    return SimpleNamespace(key_expr=key, payload=SimpleNamespace(to_bytes=lambda: payload))


def test_the_address_book_follows_the_latest_address_and_counts_junk():
    p = "circumnav/t"
    book = fastpath.AddressBook(lambda key: wire.agent_of_key(key, wire.fast_pose_key(p, "*")))
    book.on_sample(_sample(wire.fast_pose_key(p, 2), wire.encode(wire.FastAddress("127.0.0.1", 4000))))
    book.on_sample(_sample(wire.fast_pose_key(p, 2), wire.encode(wire.FastAddress("127.0.0.1", 4000))))
    assert book.to == {2: ("127.0.0.1", 4000)} and book.updates == 1
    # a restarted agent's new port replaces the old one
    book.on_sample(_sample(wire.fast_pose_key(p, 2), wire.encode(wire.FastAddress("127.0.0.1", 4100))))
    assert book.to[2] == ("127.0.0.1", 4100) and book.updates == 2
    book.on_sample(_sample(wire.fast_pose_key(p, 3), b"junk"))
    book.on_sample(_sample(f"{p}/fast/pose/x", wire.encode(wire.FastAddress("h", 1))))
    assert book.bad == 2 and 3 not in book.to


def test_the_advertiser_publishes_at_once_then_once_a_period():
    sent: list[bytes] = []
    ad = fastpath.Advertiser(sent.append, wire.FastAddress("127.0.0.1", 4000), period=1.0)
    assert ad.due(10.0) == 11.0 and len(sent) == 1
    ad.due(10.5)
    assert len(sent) == 1
    ad.due(11.0)
    assert len(sent) == 2 and wire.decode(sent[0]) == wire.FastAddress("127.0.0.1", 4000)


@pytest.mark.parametrize(
    ("values", "key", "expected"),
    [
        ({"zenoh.auth.enabled": "true"}, "fastpath.enabled", "bypass Zenoh's TLS and access"),
        ({"zenoh.tls.enabled": "true"}, "fastpath.enabled", "zenoh.tls.enabled"),
        ({"fastpath.watch_hz": "150"}, "fastpath.watch_hz", "<= the 100 poses a second"),
        ({"fastpath.watch_hz": "30", "rates.agent_pose_hz": "25", "rates.control_hz": "20"},
         "fastpath.watch_hz", "<= the 25 poses a second"),
        ({"fastpath.watch_hz": "0"}, "fastpath.watch_hz", "> 0"),
        ({"fastpath.host": '"two words"'}, "fastpath.host", "IPv4 address or a host"),
    ],
)
def test_the_config_refuses_a_fast_path_it_cannot_run(values, key, expected):
    with pytest.raises(ConfigError) as err:
        load_config(None, {"fastpath.enabled": "true", **values})
    assert key in str(err.value) and expected in str(err.value)


def test_the_fast_path_is_off_by_default_and_watches_at_20_hz():
    cfg = load_config(None, {})
    assert not cfg.fastpath.enabled and not cfg.fastpath.cloud_datagrams()
    assert load_config(None, {"fastpath.enabled": "true"}).fastpath.cloud_datagrams()
    off = {"fastpath.enabled": "true", "fastpath.cloud": "false"}
    assert not load_config(None, off).fastpath.cloud_datagrams()
    assert load_config(None, {"fastpath.enabled": "true"}).watch_every == 5
    # agents at 25 poses/s: every 5th of those sent would be 5 a second; every one (25) is nearest
    thin = {"fastpath.enabled": "true", "rates.agent_pose_hz": "25", "rates.control_hz": "20"}
    assert load_config(None, thin).watch_every == 1
    assert load_config(None, {**thin, "fastpath.watch_hz": "5"}).watch_every == 5

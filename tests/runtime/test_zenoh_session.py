"""Zenoh session config (pure) and real sessions on loopback: pub/sub both ways, liveliness, router."""

from __future__ import annotations

import json
import os
import pathlib
import threading
import time
from collections.abc import Callable

import pytest

from ddc.runtime import session as zs
from ddc.runtime.session import ZenohCfg, open_session
from ddc.runtime.topics import Node, declare_alive, key, list_alive, watch_alive

WAIT_S = 20.0  # generous: a loaded 2-core CI box may be slow, we never assert on speed


def wait_until(cond: Callable[[], bool], timeout_s: float = WAIT_S, poll_s: float = 0.02) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if cond():
            return True
        time.sleep(poll_s)
    return cond()


# -- pure config --------------------------------------------------------------------------------


def test_default_config_is_explicit_and_loopback() -> None:
    d = zs.zenoh_config_dict(ZenohCfg())
    assert d["mode"] == "peer"
    assert d["connect/endpoints"] == ["tcp/127.0.0.1:7447"]
    assert d["listen/endpoints"] == ["tcp/127.0.0.1:0"]
    assert d["scouting/multicast/enabled"] is False
    assert d["scouting/multicast/listen"] is False
    assert d["scouting/gossip/enabled"] is True
    assert d["scouting/gossip/multihop"] is False
    assert d["transport/shared_memory/enabled"] is False
    assert d["connect/exit_on_failure"] is False
    assert d["connect/timeout_ms"] == -1  # keep retrying in the background: a role may start first


def test_config_renders_into_zenoh() -> None:
    cfg = ZenohCfg(connect=("tcp/127.0.0.1:1234",), listen=("tcp/127.0.0.1:0",), shared_memory=True)
    conf = zs.zenoh_config(cfg)
    assert json.loads(conf.get_json("connect/endpoints")) == ["tcp/127.0.0.1:1234"]
    assert json.loads(conf.get_json("scouting/multicast/enabled")) is False
    assert json.loads(conf.get_json("transport/shared_memory/enabled")) is True
    router = zs.zenoh_config_dict(zs.router_cfg("tcp/127.0.0.1:9"))
    assert router["mode"] == "router" and router["listen/endpoints"] == ["tcp/127.0.0.1:9"]
    assert router["connect/endpoints"] == []


def test_config_file_is_overridden_by_fields(tmp_path: pathlib.Path) -> None:
    f = tmp_path / "z.json5"
    f.write_text(
        '{ mode: "client", scouting: { multicast: { enabled: true } }, queries_default_timeout: 1234 }'
    )
    conf = zs.zenoh_config(ZenohCfg(config_file=f))
    assert json.loads(conf.get_json("mode")) == "peer"
    assert json.loads(conf.get_json("scouting/multicast/enabled")) is False
    assert json.loads(conf.get_json("queries_default_timeout")) == 1234  # the file's other settings stay


def test_cfg_validation() -> None:
    with pytest.raises(ValueError, match="mode"):
        ZenohCfg(mode="bogus")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="endpoint"):
        ZenohCfg(connect=("127.0.0.1:7447",))
    with pytest.raises(ValueError, match="client"):
        ZenohCfg(mode="client", connect=())
    with pytest.raises(ValueError, match="router"):
        ZenohCfg(mode="router", listen=())


def test_env_then_flags_precedence() -> None:
    env = {
        zs.ENV_MODE: "client",
        zs.ENV_CONNECT: "tcp/127.0.0.1:1000, tcp/127.0.0.1:1001",
        zs.ENV_LISTEN: "",
    }
    cfg = zs.zenoh_cfg_from_env(env=env)
    assert cfg.mode == "client"
    assert cfg.connect == ("tcp/127.0.0.1:1000", "tcp/127.0.0.1:1001")
    assert cfg.listen == ()
    from ddc.runtime.role import parse_role
    from ddc.sim_worker.config import SimCfg

    # a role's defaults come from the environment, its --zenoh.* flags beat them
    os_env = dict(os.environ)
    try:
        os.environ.clear()
        os.environ.update(env)
        args = parse_role(SimCfg, ["--mode", "lockstep", "--zenoh.mode", "peer", "--zenoh.connect", "tcp/h:1",
                                   "tcp/h:2"], prog="ddc sim", description="")
        assert args.cfg.mode == "lockstep"  # a role's own --mode does not collide with --zenoh.mode
        assert args.zenoh.mode == "peer"  # flag beats env
        assert args.zenoh.connect == ("tcp/h:1", "tcp/h:2")
        assert args.zenoh.listen == ()  # from env
        os.environ.clear()
        assert parse_role(SimCfg, [], prog="ddc sim", description="").zenoh == ZenohCfg()
        args = parse_role(SimCfg, ["--zenoh.shared-memory", "--zenoh.listen"], prog="ddc sim", description="")
        assert args.zenoh.shared_memory is True and args.zenoh.listen == ()
    finally:
        os.environ.clear()
        os.environ.update(os_env)


def test_endpoint_helpers() -> None:
    assert zs.endpoint_host_port("tcp/127.0.0.1:7447") == ("127.0.0.1", 7447)
    assert zs.endpoint_host_port("tcp/[::1]:7447") == ("::1", 7447)
    with pytest.raises(ValueError):
        zs.endpoint_host_port("unixsock-stream//tmp/x")
    ep = zs.free_tcp_endpoint()
    assert ep.startswith("tcp/127.0.0.1:") and not zs.probe_endpoint(ep)


# -- real sessions on loopback ----------------------------------------------------------------


class Inbox:
    def __init__(self) -> None:
        self.items: list[bytes] = []
        self.lock = threading.Lock()

    def __call__(self, sample) -> None:
        with self.lock:
            self.items.append(sample.payload.to_bytes())


def _exchange_both_ways(a, b) -> None:
    """a -> b on one key, b -> a on another: publish until received (discovery takes a moment)."""
    to_b, to_a = Inbox(), Inbox()
    sub_b = b.declare_subscriber("ddc/test/a2b", to_b)
    sub_a = a.declare_subscriber("ddc/test/b2a", to_a)
    pub_a = a.declare_publisher("ddc/test/a2b")
    pub_b = b.declare_publisher("ddc/test/b2a")

    def _pump() -> bool:
        pub_a.put(b"from-a")
        pub_b.put(b"from-b")
        return bool(to_b.items) and bool(to_a.items)

    assert wait_until(_pump, poll_s=0.05), "no message crossed within the timeout"
    assert to_b.items[0] == b"from-a" and to_a.items[0] == b"from-b"
    for obj in (sub_a, sub_b, pub_a, pub_b):
        obj.undeclare()


@pytest.mark.e2e
def test_two_peers_on_a_free_port_exchange_both_ways_and_see_liveliness() -> None:
    ep = zs.free_tcp_endpoint()
    listener = ZenohCfg(connect=(), listen=(ep,))
    dialer = ZenohCfg(connect=(ep,), listen=())
    with open_session(listener) as a, open_session(dialer) as b:
        _exchange_both_ways(a, b)

        events: list[tuple[str, str, bool]] = []
        watcher = watch_alive(b, "sim", lambda r, i, alive: events.append((r, i, alive)))
        token = declare_alive(a, "sim", "0")
        assert wait_until(lambda: ("sim", "0", True) in events)
        assert ("sim", "0") in list_alive(b, "sim")
        other = declare_alive(a, "ctrl", "0")  # another role: not reported to a "sim" watcher
        token.undeclare()
        assert wait_until(lambda: ("sim", "0", False) in events)
        assert all(r == "sim" for r, _, _ in events)
        other.undeclare()
        watcher.undeclare()


@pytest.mark.e2e
def test_liveliness_disappears_when_the_session_closes() -> None:
    ep = zs.free_tcp_endpoint()
    with open_session(ZenohCfg(connect=(), listen=(ep,))) as watcher_session:
        events: list[tuple[str, str, bool]] = []
        watch_alive(watcher_session, None, lambda r, i, alive: events.append((r, i, alive)))
        doomed = open_session(ZenohCfg(connect=(ep,), listen=()))
        declare_alive(doomed, "worker", "w1")
        assert wait_until(lambda: ("worker", "w1", True) in events)
        doomed.close()
        assert wait_until(lambda: ("worker", "w1", False) in events)


@pytest.mark.e2e
def test_router_scheme_peers_link_directly_and_survive_the_router() -> None:
    ep = zs.free_tcp_endpoint()
    router = zs.start_router(ep)
    try:
        # the default peer config, only pointed at this test's private router
        a = open_session(zs.peer_cfg(ep))
        b = open_session(zs.peer_cfg(ep))
        with a, b:
            _exchange_both_ways(a, b)
            assert wait_until(lambda: str(b.info.zid()) in {str(z) for z in a.info.peers_zid()}), (
                "gossip should have linked the two peers directly"
            )
            router.close()
            _exchange_both_ways(a, b)  # the direct peer link does not need the router
    finally:
        if not router.is_closed():
            router.close()


@pytest.mark.e2e
def test_peer_may_start_before_its_router() -> None:
    ep = zs.free_tcp_endpoint()
    a = open_session(zs.peer_cfg(ep))  # nobody listens yet: open returns, connects in the background
    b = open_session(zs.peer_cfg(ep))
    router = zs.start_router(ep)
    try:
        with a, b:
            _exchange_both_ways(a, b)
    finally:
        router.close()


@pytest.mark.e2e
def test_node_over_real_zenoh_counts_garbage(json_codec) -> None:
    ep = zs.free_tcp_endpoint()
    with (
        open_session(ZenohCfg(connect=(), listen=(ep,))) as a,
        open_session(ZenohCfg(connect=(ep,), listen=())) as b,
    ):
        reader, writer = Node(b, codec=json_codec), Node(a, codec=json_codec)
        got = []
        reader.subscribe("lowstate", got.append)
        LowState = json_codec.MESSAGE_TYPES["LowState"]
        raw = a.declare_publisher(key("lowstate"))

        def _pump() -> bool:
            writer.publish("lowstate", LowState(tick=1))
            raw.put(b"\xffnot a message")
            return bool(got) and reader.drop_counts.get("lowstate", 0) > 0

        assert wait_until(_pump, poll_s=0.05)
        assert all(m.tick == 1 for m in got)
        raw.undeclare()
        reader.close()
        writer.close()


@pytest.mark.e2e
def test_node_with_the_real_codec() -> None:
    schemas = pytest.importorskip("ddc.schemas")
    episode = schemas.Episode(episode_id="e1", clip_id="c1", seed=3, support_side="left", start_frame=0)
    ep = zs.free_tcp_endpoint()
    with (
        open_session(ZenohCfg(connect=(), listen=(ep,))) as a,
        open_session(ZenohCfg(connect=(ep,), listen=())) as b,
    ):
        got = []
        with Node(b, robot="env0") as reader, Node(a, robot="env0") as writer:
            reader.subscribe("episode", got.append)
            assert wait_until(lambda: writer.publish("episode", episode) or bool(got), poll_s=0.05)
            assert got[0].episode_id == "e1" and got[0].seed == 3
            with pytest.raises(TypeError):
                writer.publish("lowcmd", episode)

"""The topic registry: keys, message names, QoS, and the typed Node (on an in-memory fake session)."""

from __future__ import annotations

import logging

import pytest
import zenoh

from ddc.runtime import topics
from ddc.runtime.topics import TOPICS, Node, TopicError, TopicTypeError, key

REALTIME = ("lowstate", "lowcmd", "lowstate_batch", "lowcmd_batch")
LOCKSTEP = ("lowstate_batch", "lowcmd_batch", "truth_batch")
SAMPLE_FIELDS = {"robot": "g1", "worker": "w0", "role": "sim", "id": "0"}


@pytest.mark.parametrize("name", sorted(TOPICS))
def test_every_topic_key_renders(name: str) -> None:
    t = TOPICS[name]
    fields = {f: SAMPLE_FIELDS[f] for f in t.fields if f != "robot"}
    k = key(name, robot="g1", **fields)
    assert "{" not in k and "}" not in k
    assert k.startswith("ddc/")
    zenoh.KeyExpr(k)  # a valid, canonical zenoh key expression
    assert t.name == name


@pytest.mark.parametrize("name", sorted(TOPICS))
def test_message_names_are_valid(name: str) -> None:
    t = TOPICS[name]
    if t.kind == "liveliness":
        assert t.message is None
    else:
        assert topics.is_message_name(t.message), t.message


def test_keys_are_unique_and_spelled_once() -> None:
    templates = [t.key for t in TOPICS.values()]
    assert len(templates) == len(set(templates))
    assert key("lowstate") == "ddc/g1/lowstate"
    assert key("lowcmd", robot="sim0") == "ddc/sim0/lowcmd"
    assert key("lowstate_batch", robot="sim0") == "ddc/sim0/lowstate_batch"
    assert key("truth") == "ddc/g1/truth"
    assert key("episode", robot="env3") == "ddc/env3/episode"
    assert key("operator") == "ddc/g1/operator"
    assert key("rollout", worker="w7") == "ddc/train/rollout/w7"
    assert key("policy") == "ddc/train/policy"
    assert key("alive", role="sim", id="0") == "ddc/alive/sim/0"
    assert {key(n) for n in ("score_job", "score_lease", "score_result", "score_heartbeat")} == {
        "ddc/score/job",
        "ddc/score/lease",
        "ddc/score/result",
        "ddc/score/heartbeat",
    }


@pytest.mark.parametrize("name", REALTIME)
def test_command_and_state_qos_is_express_realtime_drop_except_lockstep_blocks(name: str) -> None:
    t = TOPICS[name]
    congestion = "block" if name in LOCKSTEP else "drop"
    assert (t.express, t.priority, t.congestion) == (True, "real_time", congestion)
    qos = t.publisher_qos()
    assert qos["express"] is True
    assert qos["priority"] == zenoh.Priority.REAL_TIME
    assert qos["congestion_control"] == (zenoh.CongestionControl.BLOCK if name in LOCKSTEP
                                         else zenoh.CongestionControl.DROP)


def test_lockstep_ticks_are_never_dropped_at_a_full_queue() -> None:
    for name in LOCKSTEP:  # nothing resends a lockstep tick: a dropped one stalls the pair
        assert TOPICS[name].congestion == "block" and TOPICS[name].reliability == "reliable", name


def test_bulk_traffic_stays_below_commands() -> None:
    order = [
        "real_time",
        "interactive_high",
        "interactive_low",
        "data_high",
        "data",
        "data_low",
        "background",
    ]
    for name in ("rollout", "policy", "score_job", "score_lease", "score_result", "score_heartbeat"):
        t = TOPICS[name]
        assert order.index(t.priority) >= order.index("data_low"), name
        assert t.congestion == "block"
    assert TOPICS["truth"].priority == "data_high" and TOPICS["truth"].congestion == "drop"
    assert TOPICS["episode"].congestion == "block" and TOPICS["episode"].reliability == "reliable"


def test_key_errors() -> None:
    with pytest.raises(TopicError, match="did you mean 'lowstate'"):
        key("lowstat")
    with pytest.raises(TopicError, match="needs field"):
        key("rollout")
    with pytest.raises(TopicError, match="has no field"):
        key("lowstate", worker="w0")
    with pytest.raises(TopicError, match="one key chunk"):
        key("lowstate", robot="a/b")
    with pytest.raises(TopicError, match="one key chunk"):
        key("lowstate", robot="")
    assert key("rollout", worker="*") == "ddc/train/rollout/*"
    with pytest.raises(TopicError):
        TOPICS["lowstate"].render(robot="*")  # wildcards only where asked for (subscribers)


def test_same_message_ignores_namespace() -> None:
    assert topics.same_message("ddc.LowState", "LowState")
    assert not topics.same_message("ddc.LowStateBatch", "LowState")
    assert topics.is_message_name("ddc.LowState") and not topics.is_message_name("lowstate")


def test_message_type_resolves_lazily(json_codec) -> None:
    assert topics.message_type("lowstate", json_codec).NAME == "LowState"
    with pytest.raises(TopicError, match="does not define"):
        topics.message_type("truth", json_codec)
    with pytest.raises(TopicError, match="liveliness"):
        topics.message_type("alive", json_codec)




def test_registry_agrees_with_the_codec() -> None:
    from ddc.schemas import codec

    resolved = set()
    for t in TOPICS.values():
        if t.message is None:  # liveliness
            continue
        cls = topics.message_type(t.name, codec)
        assert topics.same_message(cls.NAME, t.message), (t.name, cls.NAME, t.message)
        resolved.add(t.name)
    # the spine's topics are among them
    assert {"lowstate", "lowcmd", "lowstate_batch", "lowcmd_batch", "truth", "truth_batch", "episode",
            "operator", "rollout", "policy"} <= resolved


# -- Node on a fake session -------------------------------------------------------------------


def test_node_publish_encodes_with_registered_qos(fake_session, json_codec) -> None:
    node = Node(fake_session, robot="env0", codec=json_codec)
    LowCmd = json_codec.MESSAGE_TYPES["LowCmd"]
    node.publish("lowcmd", LowCmd(tick=1))
    node.publish("lowcmd", LowCmd(tick=2))
    assert len(fake_session.publishers) == 1  # declared once, reused
    pub = fake_session.publishers[0]
    assert pub.key == "ddc/env0/lowcmd"
    assert pub.qos == TOPICS["lowcmd"].publisher_qos()
    assert [json_codec.decode(p).tick for p in pub.puts] == [1, 2]
    node.publish("lowcmd", LowCmd(tick=3), robot="env1")
    assert fake_session.publishers[1].key == "ddc/env1/lowcmd"
    node.close()
    assert all(p.undeclared for p in fake_session.publishers)


def test_node_publish_refuses_the_wrong_message_type(fake_session, json_codec) -> None:
    node = Node(fake_session, codec=json_codec)
    LowState = json_codec.MESSAGE_TYPES["LowState"]
    with pytest.raises(TopicTypeError, match=r"'lowcmd'.*carries LowCmd.*LowState"):
        node.publish("lowcmd", LowState(tick=0))
    with pytest.raises(TypeError):  # TopicTypeError is a TypeError too
        node.publish("lowcmd", object())
    with pytest.raises(TopicError, match="liveliness"):
        node.publish("alive", LowState(tick=0))
    assert fake_session.publishers == []  # nothing declared, nothing sent


def test_node_subscribe_decodes_and_counts_drops(fake_session, json_codec, caplog) -> None:
    node = Node(fake_session, codec=json_codec)
    got = []
    node.subscribe("lowstate", got.append)
    LowState = json_codec.MESSAGE_TYPES["LowState"]
    LowCmd = json_codec.MESSAGE_TYPES["LowCmd"]
    with caplog.at_level(logging.WARNING, logger="ddc.runtime.topics"):
        fake_session.deliver("ddc/g1/lowstate", json_codec.encode(LowState(tick=5)))
        fake_session.deliver("ddc/g1/lowstate", b"\x00garbage")
        fake_session.deliver("ddc/g1/lowstate", json_codec.encode(LowCmd(tick=6)))  # wrong type
        for _ in range(20):
            fake_session.deliver("ddc/g1/lowstate", b"{")
    assert [m.tick for m in got] == [5]
    assert node.drop_counts == {"lowstate": 22}
    assert 1 <= sum("dropped undecodable" in r.message for r in caplog.records) <= Node._LOG_FIRST


def test_node_handler_errors_never_escape(fake_session, json_codec) -> None:
    node = Node(fake_session, codec=json_codec)

    def broken(_msg) -> None:
        raise RuntimeError("boom")

    node.subscribe("lowstate", broken)
    LowState = json_codec.MESSAGE_TYPES["LowState"]
    fake_session.deliver("ddc/g1/lowstate", json_codec.encode(LowState(tick=1)))  # must not raise
    assert node.handler_errors == {"lowstate": 1}
    assert node.drop_counts == {}


def test_node_subscribe_with_key_and_wildcards(fake_session, json_codec) -> None:
    node = Node(fake_session, codec=json_codec)
    got = []
    sub = node.subscribe("lowstate", lambda k, m: got.append((k, m.tick)), robot="*", with_key=True)
    assert sub.key == "ddc/*/lowstate"
    LowState = json_codec.MESSAGE_TYPES["LowState"]
    sub.handler(
        type(
            "S",
            (),
            {"key_expr": "ddc/env2/lowstate", "payload": _Payload(json_codec.encode(LowState(tick=9)))},
        )()
    )
    assert got == [("ddc/env2/lowstate", 9)]
    with pytest.raises(TopicError, match="does not define"):
        node.subscribe("truth", got.append)


class _Payload:
    def __init__(self, data: bytes) -> None:
        self.data = data

    def to_bytes(self) -> bytes:
        return self.data

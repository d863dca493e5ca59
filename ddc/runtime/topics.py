"""The topic registry: the one place a Zenoh key expression is spelled (docs/protocols.md §2).

Each :class:`Topic` maps a short name (what stack files and code refer to) to a key template, the
``NAME`` of the message type it carries (resolved lazily through ``ddc.schemas.codec.MESSAGE_TYPES``,
so importing this module imports no schema) and the QoS every publisher on it is declared with.

Keys
----
=================  ================================  ===============  ================================
name               key                               message          QoS
=================  ================================  ===============  ================================
lowstate           ``ddc/{robot}/lowstate``          LowState         real-time, express, drop
lowcmd             ``ddc/{robot}/lowcmd``            LowCmd           real-time, express, drop
lowstate_batch     ``ddc/{robot}/lowstate_batch``    LowStateBatch    real-time, express, drop
lowcmd_batch       ``ddc/{robot}/lowcmd_batch``      LowCmdBatch      real-time, express, drop
truth              ``ddc/{robot}/truth``             SimTruth         data-high, drop
truth_batch        ``ddc/{robot}/truth_batch``       SimTruthBatch    data-high, drop
episode            ``ddc/{robot}/episode``           Episode          interactive-high, block
control_status     ``ddc/{robot}/control_status``    ControlStatus    data, drop
sim_status         ``ddc/{robot}/sim_status``        SimStatus        data, drop
operator           ``ddc/{robot}/operator``          Operator         interactive-high, block
rollout            ``ddc/train/rollout/{worker}``    RolloutChunk     data-low, block
policy             ``ddc/train/policy``              PolicyWeights    data-low, block
score_job          ``ddc/score/job``                 ScoreJob         background, block
score_lease        ``ddc/score/lease``               ScoreLease       data-low, block
score_result       ``ddc/score/result``              ScoreResult      background, block
score_heartbeat    ``ddc/score/heartbeat``           ScoreHeartbeat   data-low, block
alive              ``ddc/alive/{role}/{id}``         (liveliness)     —
=================  ================================  ===============  ================================

Batched envs: **one batched message on one key**. A batched (lockstep) sim worker is one robot named
after the worker, e.g. ``sim0``: it publishes ``LowStateBatch`` (K envs stacked, the env index is the
position in the batch) on ``ddc/sim0/lowstate_batch`` and reads ``LowCmdBatch`` on
``ddc/sim0/lowcmd_batch``, ``SimTruthBatch`` on ``ddc/sim0/truth_batch``. A single-env worker or the
real-robot bridge uses the plain topics (``ddc/g1/lowstate``). One message per tick for all K envs
amortizes the per-message cost (docs/architecture.md §7) and keeps a lockstep tick atomic.

QoS: every command/state stream is ``express`` (no batching delay), priority ``REAL_TIME`` and, in
realtime, congestion control ``DROP`` (a stale command is worse than a lost one). The batched lockstep
streams (``lowstate_batch``, ``lowcmd_batch``, ``truth_batch``) ``BLOCK`` instead: a lockstep pair waits
for every tick anyway, and one message dropped at a full queue on a loaded machine stalled a scoring
batch until its timeout (600 s) — nothing resends a tick. Bulk traffic sits on
``DATA_LOW``/``BACKGROUND`` with ``BLOCK`` (it must arrive, but may never delay a command). All topics
ask for reliable links: the stack only configures TCP links, lockstep needs every tick's message,
and freshness in realtime comes from ``DROP`` + ``express``, not from losing packets.

Message names: the registry spells the bare type name (``LowState``). The codec may register its
classes under a namespaced wire ``NAME`` (``ddc.LowState``): a leading ``<namespace>.`` is ignored
wherever types are compared (:func:`same_message`), so stack files may write either form. The
``rollout``..``score_*`` names are the contract with ``ddc.schemas`` for types not written yet;
:func:`message_type` says clearly when a name is not (yet) in the codec.
"""

from __future__ import annotations

import contextlib
import difflib
import functools
import importlib
import logging
import re
import string
import threading
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from types import MappingProxyType
from typing import Any, Literal, Protocol, cast

import zenoh

log = logging.getLogger(__name__)

Priority = Literal[
    "real_time", "interactive_high", "interactive_low", "data_high", "data", "data_low", "background"
]
Congestion = Literal["drop", "block"]
ReliabilityKind = Literal["reliable", "best_effort"]
TopicKind = Literal["pubsub", "liveliness"]

DEFAULT_ROBOT = "g1"

ROLES: tuple[str, ...] = (
    "control", "bridge", "sim", "scorer", "score_worker", "viewer", "trainer", "rollout", "operator", "launcher",
)
"""Every role a secured stack knows, i.e. the certificate names the access-control list speaks of:
``control`` the LowCmd loop, ``bridge`` the real-robot DDS bridge, ``sim`` a sim worker, ``scorer`` a
scoring coordinator / trial runner, ``score_worker`` a scoring worker, ``viewer`` a Rerun viewer,
``trainer`` the learner, ``rollout`` a rollout worker, ``operator`` a person's console, ``launcher`` the
stack supervisor."""
_TELEMETRY_READERS = ROLES  # what the robot does is readable by every admitted role

_CHUNK_RE = re.compile(r"^[A-Za-z0-9_.\-]+$")
_NAME_RE = re.compile(r"^(?:[a-z][a-z0-9_]*\.)*[A-Z][A-Za-z0-9]*$")


class TopicError(ValueError):
    """Unknown topic, bad key field, or a topic used in a way its registry entry does not allow."""


class TopicTypeError(TopicError, TypeError):
    """A message of the wrong type for a topic (e.g. a ``LowState`` published on ``lowcmd``)."""


@dataclass(frozen=True, kw_only=True)
class Topic:
    """One registry entry: key template, message type and QoS."""

    name: str
    """Short name used by code and stack files, e.g. `lowstate`."""
    key: str
    """Key expression template, e.g. `ddc/{robot}/lowstate`; `{field}` chunks are filled by `key()`."""
    message: str | None
    """`NAME` of the message type carried (a class in `ddc.schemas`); None for liveliness topics."""
    priority: Priority = "data"
    """Zenoh priority every publisher on this topic is declared with."""
    congestion: Congestion = "block"
    """Congestion control: `drop` (fresh data wins) or `block` (every message must get through)."""
    express: bool = False
    """Send immediately instead of waiting to batch with other messages."""
    reliability: ReliabilityKind = "reliable"
    """Link reliability asked for by publishers."""
    kind: TopicKind = "pubsub"
    """`pubsub` (publishers/subscribers) or `liveliness` (tokens only)."""
    doc: str = ""
    """Who writes, who reads, at what rate."""
    writers: tuple[str, ...] = ()
    """Roles (certificate names) that may publish on this topic in a secured stack: least privilege, the
    router drops a put from any other role (`runtime.security`). Liveliness topics: roles that may hold
    a token."""
    readers: tuple[str, ...] = ()
    """Roles that may subscribe to (and query) this topic in a secured stack."""

    @functools.cached_property
    def fields(self) -> tuple[str, ...]:
        """The ``{placeholders}`` of the key template, in order."""
        return tuple(f for _, f, _, _ in string.Formatter().parse(self.key) if f)

    def render(self, *, robot: str = DEFAULT_ROBOT, wildcards: bool = False, **fields: str) -> str:
        """Fill the key template; ``robot`` is ignored by templates without ``{robot}``.

        Args:
            robot: the robot (or batched worker) name for ``{robot}`` templates.
            wildcards: allow ``*``/``**`` as field values (subscribers only).
            fields: values for the other placeholders (``worker``, ``role``, ``id``).
        """
        return self.render_fields(fields, robot=robot, wildcards=wildcards)

    def render_fields(
        self, fields: Mapping[str, str], *, robot: str = DEFAULT_ROBOT, wildcards: bool = False
    ) -> str:
        """:meth:`render` with the placeholder values as a mapping."""
        needed = self.fields
        values = dict(fields)
        if "robot" in needed:
            values.setdefault("robot", robot)
        unknown = sorted(set(values) - set(needed))
        if unknown:
            raise TopicError(f"topic {self.name!r} ({self.key}) has no field(s) {unknown}")
        missing = [f for f in needed if f not in values]
        if missing:
            raise TopicError(f"topic {self.name!r} ({self.key}) needs field(s) {missing}")
        for f, v in values.items():
            if not isinstance(v, str):
                raise TopicError(f"topic {self.name!r}: field {f}={v!r} must be a string")
            if wildcards and v in ("*", "**"):
                continue
            if not _CHUNK_RE.match(v):
                raise TopicError(
                    f"topic {self.name!r}: field {f}={v!r} must be one key chunk of letters, digits, "
                    "'_', '-', '.'" + (" (or * / **)" if wildcards else "")
                )
        return self.key.format(**values)

    def publisher_qos(self) -> dict[str, Any]:
        """Keyword arguments for ``Session.declare_publisher`` implementing this topic's QoS."""
        return {
            "priority": _PRIORITIES[self.priority](),
            "congestion_control": _CONGESTION[self.congestion](),
            "express": self.express,
            "reliability": _RELIABILITY[self.reliability](),
        }


# the zenoh enums, looked up at call time (keeps the registry a plain, printable table)
_PRIORITIES: dict[str, Callable[[], zenoh.Priority]] = {
    "real_time": lambda: zenoh.Priority.REAL_TIME,
    "interactive_high": lambda: zenoh.Priority.INTERACTIVE_HIGH,
    "interactive_low": lambda: zenoh.Priority.INTERACTIVE_LOW,
    "data_high": lambda: zenoh.Priority.DATA_HIGH,
    "data": lambda: zenoh.Priority.DATA,
    "data_low": lambda: zenoh.Priority.DATA_LOW,
    "background": lambda: zenoh.Priority.BACKGROUND,
}
_CONGESTION: dict[str, Callable[[], zenoh.CongestionControl]] = {
    "drop": lambda: zenoh.CongestionControl.DROP,
    "block": lambda: zenoh.CongestionControl.BLOCK,
}
_RELIABILITY: dict[str, Callable[[], zenoh.Reliability]] = {
    "reliable": lambda: zenoh.Reliability.RELIABLE,
    "best_effort": lambda: zenoh.Reliability.BEST_EFFORT,
}


def _realtime(name: str, key: str, message: str, doc: str, *, writers: tuple[str, ...],
              readers: tuple[str, ...] = _TELEMETRY_READERS, congestion: Congestion = "drop") -> Topic:
    return Topic(
        name=name, key=key, message=message, priority="real_time", congestion=congestion, express=True, doc=doc,
        writers=writers, readers=readers,
    )


def _bulk(name: str, key: str, message: str, doc: str, *, writers: tuple[str, ...], readers: tuple[str, ...],
          priority: Priority = "data_low") -> Topic:
    return Topic(name=name, key=key, message=message, priority=priority, congestion="block", doc=doc,
                 writers=writers, readers=readers)


_REGISTRY: tuple[Topic, ...] = (
    _realtime(
        "lowstate", "ddc/{robot}/lowstate", "LowState",
        "sim worker or bridge -> controller; 500 Hz realtime, once per tick lockstep",
        writers=("sim", "bridge"),
    ),
    _realtime(
        "lowcmd", "ddc/{robot}/lowcmd", "LowCmd",
        "controller -> sim worker or bridge; 50 Hz policy, held/repeated at 500 Hz",
        writers=("control", "bridge"),
    ),
    _realtime(
        "lowstate_batch", "ddc/{robot}/lowstate_batch", "LowStateBatch",
        "batched sim worker (robot = worker name, e.g. sim0) -> batched controller/rollout; per tick",
        writers=("sim",), congestion="block",
    ),
    _realtime(
        "lowcmd_batch", "ddc/{robot}/lowcmd_batch", "LowCmdBatch",
        "batched controller/rollout -> batched sim worker; per tick",
        writers=("control",), congestion="block",
    ),
    Topic(
        name="truth", key="ddc/{robot}/truth", message="SimTruth", priority="data_high", congestion="drop",
        doc="sim worker -> scorer, trainer; privileged ground truth once per control tick",
        writers=("sim",), readers=_TELEMETRY_READERS,
    ),
    Topic(
        name="truth_batch", key="ddc/{robot}/truth_batch", message="SimTruthBatch", priority="data_high",
        congestion="block", doc="batched sim worker -> scorer, trainer; once per control tick",
        writers=("sim",), readers=_TELEMETRY_READERS,
    ),
    Topic(
        name="episode", key="ddc/{robot}/episode", message="Episode", priority="interactive_high",
        congestion="block", doc="scorer/trainer -> sim worker + controller; episode start/reset",
        writers=("scorer", "trainer"), readers=_TELEMETRY_READERS,
    ),
    Topic(
        name="operator", key="ddc/{robot}/operator", message="Operator", priority="interactive_high",
        congestion="block", doc="operator -> sim worker + controller; start/stop, band, reset, shutdown",
        writers=("operator", "launcher"), readers=_TELEMETRY_READERS,
    ),
    Topic(
        name="control_status", key="ddc/{robot}/control_status", message="ControlStatus", priority="data",
        congestion="drop", doc="controller -> viewers, tests, operators; mode, faults, drops at 50 Hz",
        writers=("control",), readers=_TELEMETRY_READERS,
    ),
    Topic(
        name="sim_status", key="ddc/{robot}/sim_status", message="SimStatus", priority="data",
        congestion="drop", doc="sim worker -> viewers, tests, operators; real-time factor, drops, every second",
        writers=("sim",), readers=_TELEMETRY_READERS,
    ),
    _bulk(
        "rollout", "ddc/train/rollout/{worker}", "RolloutChunk",
        "rollout worker -> trainer; obs, critic obs, action, reward, done, policy version per chunk",
        writers=("rollout",), readers=("trainer",),
    ),
    _bulk("policy", "ddc/train/policy", "PolicyWeights", "trainer -> rollout workers; every N updates",
          writers=("trainer",), readers=("trainer", "rollout")),
    _bulk("score_job", "ddc/score/job", "ScoreJob", "coordinator -> scoring workers; per clip",
          writers=("scorer",), readers=("scorer", "score_worker"), priority="background"),
    _bulk("score_lease", "ddc/score/lease", "ScoreLease", "coordinator <-> scoring workers; job leases",
          writers=("scorer", "score_worker"), readers=("scorer", "score_worker")),
    _bulk("score_result", "ddc/score/result", "ScoreResult", "scoring workers -> coordinator; per clip",
          writers=("score_worker",), readers=("scorer",), priority="background"),
    _bulk("score_heartbeat", "ddc/score/heartbeat", "ScoreHeartbeat",
          "scoring workers -> coordinator; lease keep-alive", writers=("score_worker",), readers=("scorer",)),
    Topic(
        name="alive", key="ddc/alive/{role}/{id}", message=None, kind="liveliness",
        doc="liveliness token of every process: role and instance id", writers=ROLES, readers=ROLES,
    ),
)  # fmt: skip

TOPICS: Mapping[str, Topic] = MappingProxyType({t.name: t for t in _REGISTRY})
"""Every registered topic by name."""


def topic(name: str) -> Topic:
    """The registry entry for ``name``; raises :class:`TopicError` (with a suggestion) if unknown."""
    try:
        return TOPICS[name]
    except KeyError:
        close = difflib.get_close_matches(name, list(TOPICS), n=1)
        hint = f" (did you mean {close[0]!r}?)" if close else ""
        raise TopicError(f"unknown topic {name!r}{hint}; known: {', '.join(TOPICS)}") from None


def key(topic_name: str, robot: str = DEFAULT_ROBOT, **fields: str) -> str:
    """The concrete key of a topic, e.g. ``key("lowstate", robot="sim0") == "ddc/sim0/lowstate"``.

    ``*`` and ``**`` are accepted as field values, for subscribing to many keys at once
    (``key("rollout", worker="*")``); publishers refuse them.
    """
    return topic(topic_name).render_fields(fields, robot=robot, wildcards=True)


# --------------------------------------------------------------------------------------------
# Message types, resolved lazily from the codec
# --------------------------------------------------------------------------------------------


class Codec(Protocol):
    """What :class:`Node` needs from ``ddc.schemas.codec`` (a module satisfies it)."""

    MESSAGE_TYPES: Mapping[str, type]

    def encode(self, msg: Any) -> bytes: ...

    def decode(self, data: bytes, expect: Any = ...) -> Any: ...


CODEC_MODULE = "ddc.schemas.codec"


def default_codec() -> Codec:
    """``ddc.schemas.codec``, imported on first use."""
    return cast(Codec, importlib.import_module(CODEC_MODULE))


def message_type(topic_name: str, codec: Codec | None = None) -> type:
    """The message class a topic carries, looked up in ``codec.MESSAGE_TYPES`` by ``NAME``."""
    t = topic(topic_name)
    if t.message is None:
        raise TopicError(f"topic {t.name!r} is a liveliness topic; it carries no messages")
    types = (codec or default_codec()).MESSAGE_TYPES
    if t.message in types:
        return types[t.message]
    for name, cls in types.items():
        if same_message(name, t.message):
            return cls
    raise TopicError(
        f"topic {t.name!r} carries {t.message!r}, which the codec does not define "
        f"(known: {', '.join(sorted(types))})"
    )


def short_message_name(name: str) -> str:
    """``ddc.LowState`` -> ``LowState`` (the namespace prefix, if any, dropped)."""
    return name.rpartition(".")[2]


def same_message(a: str | None, b: str | None) -> bool:
    """Whether two message type names denote the same type (namespace prefixes ignored)."""
    if a is None or b is None:
        return a is b
    return short_message_name(a) == short_message_name(b)


# --------------------------------------------------------------------------------------------
# Raw declarations with the registered QoS
# --------------------------------------------------------------------------------------------


def _pubsub(topic_name: str) -> Topic:
    t = topic(topic_name)
    if t.kind != "pubsub":
        raise TopicError(f"topic {t.name!r} is a liveliness topic: use declare_alive / watch_alive")
    return t


def publisher(
    session: zenoh.Session, topic_name: str, robot: str = DEFAULT_ROBOT, **fields: str
) -> zenoh.Publisher:
    """Declare a publisher on a topic's concrete key with the topic's QoS (payloads are raw bytes)."""
    t = _pubsub(topic_name)
    return session.declare_publisher(t.render_fields(fields, robot=robot), **t.publisher_qos())


def subscriber(
    session: zenoh.Session,
    topic_name: str,
    handler: Callable[[zenoh.Sample], Any],
    robot: str = DEFAULT_ROBOT,
    **fields: str,
) -> zenoh.Subscriber[None]:
    """Declare a callback subscriber on a topic (``*``/``**`` field values allowed); raw samples."""
    t = _pubsub(topic_name)
    return session.declare_subscriber(t.render_fields(fields, robot=robot, wildcards=True), handler)


# --------------------------------------------------------------------------------------------
# Liveliness
# --------------------------------------------------------------------------------------------


def alive_key(role: str, id: str) -> str:
    """``ddc/alive/<role>/<id>``."""
    return TOPICS["alive"].render(role=role, id=id)


def declare_alive(session: zenoh.Session, role: str, id: str) -> zenoh.LivelinessToken:
    """Announce this process as ``role``/``id``; the token vanishes when undeclared or the session dies."""
    return session.liveliness().declare_token(alive_key(role, id))


def _parse_alive(key_expr: str) -> tuple[str, str] | None:
    parts = key_expr.split("/")
    if len(parts) == 4 and parts[0] == "ddc" and parts[1] == "alive":
        return parts[2], parts[3]
    return None


def watch_alive(
    session: zenoh.Session,
    role: str | None,
    on_change: Callable[[str, str, bool], Any],
    *,
    history: bool = True,
) -> zenoh.Subscriber[None]:
    """Call ``on_change(role, id, alive)`` whenever a liveliness token of ``role`` (None: any role)
    appears (``alive=True``) or disappears (``False``); with ``history``, tokens alive now are
    reported at once. Exceptions raised by ``on_change`` are logged, never propagated.
    """
    pattern = TOPICS["alive"].render(role=role or "*", id="*", wildcards=True)

    def _on_sample(sample: zenoh.Sample) -> None:
        parsed = _parse_alive(str(sample.key_expr))
        if parsed is None:
            return
        try:
            on_change(parsed[0], parsed[1], sample.kind == zenoh.SampleKind.PUT)
        except Exception:
            log.exception("watch_alive callback failed for %s", sample.key_expr)

    return session.liveliness().declare_subscriber(pattern, _on_sample, history=history)


def list_alive(
    session: zenoh.Session, role: str | None = None, timeout_s: float = 2.0
) -> set[tuple[str, str]]:
    """The ``(role, id)`` pairs alive right now (a liveliness query, waits up to ``timeout_s``)."""
    pattern = TOPICS["alive"].render(role=role or "*", id="*", wildcards=True)
    found: set[tuple[str, str]] = set()
    for reply in session.liveliness().get(pattern, timeout=timeout_s):
        sample = reply.ok
        if sample is not None and (parsed := _parse_alive(str(sample.key_expr))) is not None:
            found.add(parsed)
    return found


# --------------------------------------------------------------------------------------------
# Node: typed publish / decode-and-count subscribe
# --------------------------------------------------------------------------------------------


class Node:
    """A role's typed view of a session: encodes on publish, decodes on receive, counts bad data.

    ``node.publish("lowcmd", msg)`` refuses a message whose ``NAME`` is not the topic's type.
    ``node.subscribe("lowstate", handler)`` calls ``handler(msg)`` with decoded messages only:
    undecodable payloads (bad schema, wrong version, wrong type, garbage) are dropped, counted in
    :attr:`drop_counts` per topic and logged (rate-limited); an exception in the handler is counted
    in :attr:`handler_errors` and logged. Nothing ever propagates into Zenoh's callback thread.

    The node does not own the session: :meth:`close` undeclares what the node declared.
    """

    #: how many drops per topic are logged one by one before logging only every ``_LOG_EVERY``-th
    _LOG_FIRST = 5
    _LOG_EVERY = 1000

    def __init__(
        self,
        session: zenoh.Session,
        *,
        robot: str = DEFAULT_ROBOT,
        codec: Codec | None = None,
        logger: logging.Logger | None = None,
    ) -> None:
        self.session = session
        self.robot = robot
        self._codec = codec
        self.log = logger or log
        self._lock = threading.Lock()
        self._publishers: dict[str, tuple[Topic, zenoh.Publisher]] = {}
        self._by_call: dict[tuple[Any, ...], tuple[Topic, zenoh.Publisher]] = {}
        self._subscribers: list[zenoh.Subscriber[None]] = []
        self._tokens: list[zenoh.LivelinessToken] = []
        self._drops: dict[str, int] = {}
        self._handler_errors: dict[str, int] = {}

    # -- codec ---------------------------------------------------------------------------------

    @property
    def codec(self) -> Codec:
        """The codec in use (``ddc.schemas.codec`` unless one was injected)."""
        if self._codec is None:
            self._codec = default_codec()
        return self._codec

    # -- publishing ----------------------------------------------------------------------------

    def _publisher(
        self, topic_name: str, robot: str | None, fields: dict[str, str]
    ) -> tuple[Topic, zenoh.Publisher]:
        # the hot path of a 500 Hz loop: one dict lookup once the publisher exists
        cache_key = (topic_name, robot or self.robot, *sorted(fields.items()))
        entry = self._by_call.get(cache_key)
        if entry is not None:
            return entry
        t = _pubsub(topic_name)
        k = t.render_fields(fields, robot=robot or self.robot)
        with self._lock:
            entry = self._publishers.get(k)
            if entry is None:
                entry = (t, self.session.declare_publisher(k, **t.publisher_qos()))
                self._publishers[k] = entry
            self._by_call[cache_key] = entry
            return entry

    def publish(self, topic_name: str, msg: Any, *, robot: str | None = None, **fields: str) -> None:
        """Encode ``msg`` and put it on the topic's key (publisher declared once, with the topic's QoS).

        Raises:
            TopicTypeError: ``msg.NAME`` is not the message type the topic carries.
        """
        t = _pubsub(topic_name)
        got = getattr(msg, "NAME", None)
        if got != t.message and (not isinstance(got, str) or not same_message(got, t.message)):
            raise TopicTypeError(
                f"topic {t.name!r} ({t.key}) carries {t.message}, refusing to publish "
                f"{got or type(msg).__name__}"
            )
        payload = self.codec.encode(msg)
        _, pub = self._publisher(topic_name, robot, fields)
        pub.put(payload)

    # -- subscribing ---------------------------------------------------------------------------

    def _count(self, table: dict[str, int], topic_name: str) -> int:
        with self._lock:
            n = table.get(topic_name, 0) + 1
            table[topic_name] = n
            return n

    def _should_log(self, n: int) -> bool:
        return n <= self._LOG_FIRST or n % self._LOG_EVERY == 0

    def subscribe(
        self,
        topic_name: str,
        handler: Callable[..., Any],
        *,
        robot: str | None = None,
        with_key: bool = False,
        **fields: str,
    ) -> zenoh.Subscriber[None]:
        """Subscribe to a topic; ``handler(msg)`` (or ``handler(key, msg)`` with ``with_key``) gets
        decoded messages of the topic's type. Field values may be ``*``/``**``.
        """
        t = _pubsub(topic_name)
        cls = message_type(topic_name, self.codec)
        codec = self.codec
        k = t.render_fields(fields, robot=robot or self.robot, wildcards=True)

        def _on_sample(sample: zenoh.Sample) -> None:
            try:
                msg = codec.decode(sample.payload.to_bytes(), expect=cls)
            except Exception as exc:  # SchemaError or worse: drop, count, carry on
                n = self._count(self._drops, topic_name)
                if self._should_log(n):
                    self.log.warning(
                        "dropped undecodable %s on %s (%d so far): %s", t.message, sample.key_expr, n, exc
                    )
                return
            try:
                if with_key:
                    handler(str(sample.key_expr), msg)
                else:
                    handler(msg)
            except Exception:
                n = self._count(self._handler_errors, topic_name)
                if self._should_log(n):
                    self.log.exception("handler for %s on %s failed (%d so far)", t.name, sample.key_expr, n)

        sub = self.session.declare_subscriber(k, _on_sample)
        with self._lock:
            self._subscribers.append(sub)
        return sub

    def subscribe_raw(self, topic_name: str, handler: Callable[[bytes], Any], *, robot: str | None = None,
                      **fields: str) -> zenoh.Subscriber[None]:
        """Subscribe to a topic without decoding: ``handler(payload)`` gets the raw bytes, and the caller
        decodes later with `decode` (which counts what it drops, as `subscribe` does). For a newest-wins
        loop that decodes only the samples it looks at: a flood then costs a queue append per sample in
        Zenoh's callback thread, not a decode."""
        t = _pubsub(topic_name)
        k = t.render_fields(fields, robot=robot or self.robot, wildcards=True)

        def _on_sample(sample: zenoh.Sample) -> None:
            try:
                handler(sample.payload.to_bytes())
            except Exception:
                n = self._count(self._handler_errors, topic_name)
                if self._should_log(n):
                    self.log.exception("handler for %s on %s failed (%d so far)", t.name, sample.key_expr, n)

        sub = self.session.declare_subscriber(k, _on_sample)
        with self._lock:
            self._subscribers.append(sub)
        return sub

    def decode(self, topic_name: str, payload: bytes) -> Any | None:
        """Decode a payload `subscribe_raw` delivered: the message, or None when it is undecodable (then
        counted in :attr:`drop_counts` and logged, rate-limited)."""
        t = _pubsub(topic_name)
        try:
            return self.codec.decode(payload, expect=message_type(topic_name, self.codec))
        except Exception as exc:  # SchemaError or worse: drop, count, carry on
            n = self._count(self._drops, topic_name)
            if self._should_log(n):
                self.log.warning("dropped undecodable %s on %s (%d so far): %s", t.message, t.key, n, exc)
            return None

    @property
    def drop_counts(self) -> dict[str, int]:
        """Undecodable messages dropped so far, per topic name (a snapshot)."""
        with self._lock:
            return dict(self._drops)

    @property
    def handler_errors(self) -> dict[str, int]:
        """Exceptions raised by subscription handlers so far, per topic name (a snapshot)."""
        with self._lock:
            return dict(self._handler_errors)

    # -- liveliness ----------------------------------------------------------------------------

    def declare_alive(self, role: str, id: str) -> zenoh.LivelinessToken:
        """Announce this node as ``role``/``id`` (undeclared by :meth:`close`)."""
        token = declare_alive(self.session, role, id)
        with self._lock:
            self._tokens.append(token)
        return token

    def watch_alive(
        self, role: str | None, on_change: Callable[[str, str, bool], Any]
    ) -> zenoh.Subscriber[None]:
        """See :func:`watch_alive`; the subscriber is undeclared by :meth:`close`."""
        sub = watch_alive(self.session, role, on_change)
        with self._lock:
            self._subscribers.append(sub)
        return sub

    # -- lifetime ------------------------------------------------------------------------------

    def close(self) -> None:
        """Undeclare every publisher, subscriber and token this node declared (not the session)."""
        with self._lock:
            subs, self._subscribers = self._subscribers, []
            pubs, self._publishers = list(self._publishers.values()), {}
            self._by_call = {}
            tokens, self._tokens = self._tokens, []
        undeclares: list[Callable[[], Any]] = [
            *(s.undeclare for s in subs),
            *(p.undeclare for _, p in pubs),
            *(t.undeclare for t in tokens),
        ]
        for undeclare in undeclares:
            with contextlib.suppress(Exception):  # already gone with a closed session
                undeclare()

    def __enter__(self) -> Node:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def is_message_name(name: object) -> bool:
    """True for a well-formed message ``NAME``: a CamelCase identifier (``LowStateBatch``), optionally
    namespaced (``ddc.LowStateBatch``)."""
    return isinstance(name, str) and bool(_NAME_RE.match(name))

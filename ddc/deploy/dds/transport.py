"""CycloneDDS transport for the G1's ``rt/lowcmd`` / ``rt/lowstate``: configuration, participant, raw I/O.

`DdsCfg` says which DDS domain and network the robot is on (the robot: domain 0 on its 192.168.123.x
interface; Unitree's simulator: domain 1 on ``lo``) and whether discovery may use multicast. `DdsLink`
opens one participant in that domain and declares, on request, the writers and readers of the two
topics with the ``unitree_hg`` types. Samples go out and come in as serialized bytes through the
binding's C layer and `ddc.deploy.dds.wire` (one numpy gather each way instead of 35 Python objects);
the topics, type names and type information on the wire are those of the IdlStruct classes, so any
unitree_hg peer matches.

QoS: writers reliable / keep-last 1 (they match best-effort and reliable readers alike and never
block), readers best-effort / keep-last `READER_DEPTH` (they match any writer). That is what Unitree's SDK gets from
CycloneDDS's defaults.

Nothing opens on import; `DdsLink` needs the ``cyclonedds`` package.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, ClassVar, Literal
from xml.sax.saxutils import quoteattr

__all__ = ["LOWCMD_TOPIC", "LOWSTATE_TOPIC", "DdsCfg", "DdsLink", "RawReader", "RawWriter", "cyclone_xml"]

log = logging.getLogger("ddc.dds")

LOWCMD_TOPIC = "rt/lowcmd"
"""The robot's command topic."""
LOWSTATE_TOPIC = "rt/lowstate"
"""The robot's state topic."""


@dataclass(frozen=True, kw_only=True)
class DdsCfg:
    """Where the robot's DDS traffic is: domain, network interface, discovery."""

    domain_id: int = 0
    """DDS domain id: 0 on the real G1, 1 for Unitree's simulator (any free id for tests)."""
    interface: str = ""
    """Network interface (``enp3s0``, ``lo``, ...) or its address; empty: CycloneDDS picks one. On the
    robot's network this must be the interface with the 192.168.123.x address."""
    peers: tuple[str, ...] = ()
    """Unicast discovery peers (addresses). With peers and ``multicast`` off nothing is multicast: tests
    use ``("127.0.0.1",)`` on ``lo``."""
    multicast: bool = True
    """Allow multicast (SPDP discovery and data). Unitree's SDK leaves it on; turn it off only together
    with ``peers`` (or on a network that drops multicast)."""
    max_participants: int = 20
    """With unicast discovery: participant indices probed on each peer (processes per host)."""
    uint8_as: Literal["byte", "uint8"] = "byte"
    """How the types' 8-bit members are declared (`ddc.deploy.dds.unitree_hg.hg_types`): ``byte`` matches
    CycloneDDS 0.10.x peers (the robot, unitree_sdk2); ``uint8`` matches peers built on the cyclonedds
    ≥ 0.11 Python binding with ``types.uint8``. Never ``uint8`` on the robot's network."""

    def __post_init__(self) -> None:
        if not 0 <= self.domain_id <= 232:
            raise ValueError(f"DDS domain id must be in [0, 232], got {self.domain_id}")
        if not self.multicast and not self.peers:
            raise ValueError("with multicast off, discovery needs unicast peers (e.g. --peers 127.0.0.1)")
        if self.max_participants < 1:
            raise ValueError("max_participants must be ≥ 1")
        if self.uint8_as not in ("byte", "uint8"):
            raise ValueError(f"uint8_as must be 'byte' or 'uint8', got {self.uint8_as!r}")

    @staticmethod
    def loopback(domain_id: int, uint8_as: Literal["byte", "uint8"] = "byte") -> DdsCfg:
        """Multicast-free loopback (interface ``lo``, peer 127.0.0.1): nothing leaves the host."""
        return DdsCfg(domain_id=domain_id, interface="lo", peers=("127.0.0.1",), multicast=False, uint8_as=uint8_as)


def cyclone_xml(cfg: DdsCfg) -> str:
    """The CycloneDDS configuration (XML) for ``cfg``."""
    general = []
    if cfg.interface:
        general.append(f"<Interfaces><NetworkInterface name={quoteattr(cfg.interface)} priority=\"default\" "
                       "multicast=\"default\"/></Interfaces>")
    general.append(f"<AllowMulticast>{'default' if cfg.multicast else 'false'}</AllowMulticast>")
    discovery = []
    if cfg.peers:
        peers = "".join(f"<Peer address={quoteattr(p)}/>" for p in cfg.peers)
        discovery.append(f"<ParticipantIndex>auto</ParticipantIndex>"
                         f"<MaxAutoParticipantIndex>{cfg.max_participants}</MaxAutoParticipantIndex>"
                         f"<Peers>{peers}</Peers>")
    return (f"<CycloneDDS><Domain id=\"any\"><General>{''.join(general)}</General>"
            f"<Discovery>{''.join(discovery)}</Discovery></Domain></CycloneDDS>")


class RawWriter:
    """Writes serialized samples (header + payload, from `ddc.deploy.dds.wire`) to one topic."""

    def __init__(self, writer: Any) -> None:
        from cyclonedds._clayer import ddspy_write

        self._writer = writer
        self._write = ddspy_write
        if getattr(writer, "_use_version_2", None):
            raise RuntimeError("the writer negotiated XCDR2; the fast path writes XCDR1 only")
        self.written = 0

    def write(self, payload: bytes) -> None:
        """Write one sample."""
        ret = self._write(self._writer._ref, payload)
        if ret < 0:
            from cyclonedds.core import DDSException

            raise DDSException(ret, "while writing a raw sample")
        self.written += 1

    @property
    def matched(self) -> int:
        """Readers currently matched to this writer."""
        return len(self._writer.get_matched_subscriptions())


class RawReader:
    """Calls ``handler(payload, t_arrival)`` (bytes, ``time.perf_counter()`` when taken) for every sample on
    a topic, in order, from a thread of its own; exceptions in the handler are counted and logged.

    No Python runs on CycloneDDS's receive path: the reader keeps the last `READER_DEPTH` samples in C
    and a waitset wakes this thread, which takes what is there. A handler that falls behind by more than
    that loses the oldest samples in C (bounded delay) instead of letting them queue, unbounded, in the
    socket buffer — which is what a handler called on the receive thread does under load. With
    ``latest_only`` (a state stream: older states are stale once a newer one is there) the handler gets
    the samples of each take newest first until it returns True (took a valid one): validation comes
    before superseding, so a bad newest sample never hides a good one before it. The samples older than
    the one it took are counted in ``superseded`` (the handler counts those it refused).
    """

    def __init__(self, participant: Any, topic: Any, handler: Callable[[bytes, float], bool | None], *,
                 name: str = "dds-reader", latest_only: bool = False) -> None:
        from cyclonedds._clayer import ddspy_take
        from cyclonedds.core import InstanceState, ReadCondition, SampleState, ViewState, WaitSet
        from cyclonedds.sub import DataReader

        self.handler_errors = 0
        self.received = 0
        self.superseded = 0
        self._reader = DataReader(participant, topic, qos=_reader_qos())
        mask = SampleState.Any | ViewState.Any | InstanceState.Any
        self._waitset = WaitSet(participant)
        self._condition = ReadCondition(self._reader, SampleState.NotRead | ViewState.Any | InstanceState.Any)
        self._waitset.attach(self._condition)
        self._stop = threading.Event()

        def loop() -> None:
            while not self._stop.is_set():
                if self._waitset.wait(50_000_000) <= 0:  # 50 ms, so close() is noticed
                    continue
                ret = ddspy_take(self._reader._ref, mask, READER_DEPTH)
                if isinstance(ret, int):
                    continue
                t = time.perf_counter()
                valid = [data for data, info in ret if info.valid_data]
                self.received += len(valid)
                if latest_only:
                    for i in range(len(valid) - 1, -1, -1):
                        if self._call(handler, valid[i], t):
                            self.superseded += i
                            break
                    continue
                for data in valid:
                    self._call(handler, data, t)

        self._thread = threading.Thread(target=loop, name=name, daemon=True)
        self._thread.start()

    def _call(self, handler: Callable[[bytes, float], bool | None], data: bytes, t: float) -> bool:
        try:
            return bool(handler(data, t))
        except Exception:
            self.handler_errors += 1
            if self.handler_errors <= 5:
                log.exception("DDS sample handler failed")
            return False

    @property
    def matched(self) -> int:
        """Writers currently matched to this reader."""
        return len(self._reader.get_matched_publications())

    def close(self) -> None:
        """Stop the thread (the handler is not called after this returns)."""
        self._stop.set()
        if self._thread is not threading.current_thread():
            self._thread.join(timeout=1.0)


READER_DEPTH = 32
"""Samples a reader keeps in C for its thread (64 ms of a 500 Hz stream)."""


def _reader_qos() -> Any:
    from cyclonedds.core import Policy, Qos

    return Qos(Policy.Reliability.BestEffort, Policy.History.KeepLast(READER_DEPTH))


def _writer_qos() -> Any:
    from cyclonedds.core import Policy, Qos

    return Qos(Policy.Reliability.Reliable(max_blocking_time=0), Policy.History.KeepLast(1))


class DdsLink:
    """One CycloneDDS participant on the robot's domain with the unitree_hg topics."""

    _domains: ClassVar[dict[int, Any]] = {}
    _domain_lock: ClassVar[threading.Lock] = threading.Lock()

    def __init__(self, cfg: DdsCfg) -> None:
        from cyclonedds.domain import Domain, DomainParticipant
        from cyclonedds.topic import Topic

        from ddc.deploy.dds.unitree_hg import hg_types

        self.cfg = cfg
        with DdsLink._domain_lock:
            # a domain's configuration is fixed once it exists in this process
            dom = DdsLink._domains.get(cfg.domain_id)
            if dom is None:
                dom = (Domain(cfg.domain_id, cyclone_xml(cfg)), cfg)
                DdsLink._domains[cfg.domain_id] = dom
            elif dom[1] != cfg:
                raise ValueError(f"DDS domain {cfg.domain_id} is already open in this process with {dom[1]}")
        self.participant = DomainParticipant(cfg.domain_id)
        self.types = hg_types(cfg.uint8_as)
        self._topics = {
            LOWCMD_TOPIC: Topic(self.participant, LOWCMD_TOPIC, self.types.LowCmd_),
            LOWSTATE_TOPIC: Topic(self.participant, LOWSTATE_TOPIC, self.types.LowState_),
        }
        self._entities: list[Any] = []
        self._readers: list[RawReader] = []

    def writer(self, topic: str) -> RawWriter:
        """A raw writer on ``rt/lowcmd`` or ``rt/lowstate``."""
        from cyclonedds.pub import DataWriter

        w = DataWriter(self.participant, self._topics[topic], qos=_writer_qos())
        self._entities.append(w)
        return RawWriter(w)

    def reader(self, topic: str, handler: Callable[[bytes, float], bool | None], *,
               latest_only: bool = False) -> RawReader:
        """A raw reader on ``rt/lowcmd`` or ``rt/lowstate`` calling ``handler(payload, t_arrival)`` (see
        `RawReader` for ``latest_only``)."""
        r = RawReader(self.participant, self._topics[topic], handler, name=f"dds-{topic}", latest_only=latest_only)
        self._readers.append(r)
        return r

    def close(self) -> None:
        """Stop the reader threads (no handler runs after this); the entities go with the participant."""
        for r in self._readers:
            r.close()
        self._readers.clear()
        self._entities.clear()

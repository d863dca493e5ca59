"""``ddc bench dds``: the real-robot path's LowState→LowCmd latency, against the plain Zenoh path, in one run.

This process plays the robot on DDS (multicast-free loopback, a domain id from the pid): it writes
``rt/lowstate`` at 500 Hz with a fresh tick and timestamps the ``rt/lowcmd`` that answers each one
(the controller echoes the state's tick in ``reserve[0]``, the bridge passes it on). The answer travels
DDS → ``ddc bridge`` → Zenoh → ``ddc control --policy hold`` → Zenoh → bridge → DDS. The baseline, in
the same run: the controller alone over Zenoh (``ddc bench loop``'s realtime latency). Figures: p50 /
p99 / max in ms and the DDS path's ratio to the baseline; the robot's period is 2 ms.
"""

from __future__ import annotations

import os
import re
import tempfile
import threading
import time
from typing import Any

import numpy as np

from ddc.runtime.spawn import spawn_role, stop_role
from ddc.tools.bench.timing import table


def dds_latency(endpoint: str, seconds: float, domain: int) -> tuple[np.ndarray, str]:
    """Latencies (s) from writing a LowState on DDS to receiving the LowCmd that answers it, and the
    bridge's own summary line (its state→command latency, measured inside the bridge)."""
    from ddc.deploy.dds import wire
    from ddc.deploy.dds.transport import LOWCMD_TOPIC, LOWSTATE_TOPIC, DdsCfg, DdsLink
    from ddc.sim_worker.env import SimEnv

    log = tempfile.TemporaryFile(mode="w+")  # noqa: SIM115 - read after the bridge has exited
    bridge = spawn_role(("bridge", "--robot", "bench", "--domain", str(domain), "--interface", "lo",
                         "--peers", "127.0.0.1", "--report-every", "0"), endpoint, stdout=log)
    ctl = spawn_role(("control", "--mode", "realtime", "--robot", "bench", "--policy", "hold", "--autostart",
                      "--safety.ramp-time", "0.2", "--report-every", "0"), endpoint)
    link = DdsLink(DdsCfg.loopback(domain))
    try:
        sent: dict[int, float] = {}
        got: dict[int, float] = {}
        lock = threading.Lock()

        def on_cmd(data: bytes, t: float) -> None:
            cmd, _ = wire.decode_lowcmd(data)
            with lock:
                got.setdefault(int(cmd.reserve[0]), t)

        link.reader(LOWCMD_TOPIC, on_cmd)
        writer = link.writer(LOWSTATE_TOPIC)
        base = SimEnv().lowstate(with_crc=False)
        period, tick = 0.002, 0
        warm = time.perf_counter() + 90.0
        measuring_from: int | None = None
        end: float | None = None
        t_next = time.perf_counter()
        while True:
            now = time.perf_counter()
            if now < t_next:  # sleep, never spin: a spinning thread would keep the GIL from the DDS listener
                time.sleep(t_next - now)
                continue
            t_next += period
            tick += 2  # the robot's clock in ms
            payload = wire.encode_lowstate(base.replace_unchecked(tick=tick), set_crc=True)
            t_pub = time.perf_counter()
            writer.write(payload)
            with lock:
                sent[tick] = t_pub
                answered = len(got)
            if measuring_from is None and answered > 50:
                measuring_from, end = tick, time.perf_counter() + seconds
            if end is not None and time.perf_counter() >= end:
                break
            if measuring_from is None and time.perf_counter() > warm:
                raise RuntimeError("no LowCmd came back through the bridge")
        time.sleep(0.1)
        assert measuring_from is not None
        with lock:
            lat = np.asarray([got[k] - sent[k] for k in sent if k >= measuring_from and k in got])
    finally:
        link.close()
        stop_role(ctl)
        stop_role(bridge)
    log.seek(0)
    summary = [line for line in log.read().splitlines() if line.startswith("bridge ")]
    log.close()
    return lat, (summary[-1] if summary else "")


def main(*, seconds: float = 5.0) -> int:
    import sys

    from ddc.tools.bench.loop import realtime_latency

    sys.setswitchinterval(0.0005)  # the DDS listener thread gets the GIL within 0.5 ms (see ddc.deploy.bridge)
    from ddc.runtime.session import ZenohCfg, free_tcp_endpoint, open_session, start_router, wait_for_endpoint

    endpoint = free_tcp_endpoint()
    router = start_router(endpoint)
    try:
        assert wait_for_endpoint(endpoint, 20.0)
        session: Any = open_session(ZenohCfg(connect=(endpoint,)))
        try:
            print("measuring the Zenoh-only baseline ...", flush=True)
            base = realtime_latency(session, endpoint, seconds) * 1e3
        finally:
            session.close()
        print("measuring the DDS path (DDS -> bridge -> Zenoh -> control -> Zenoh -> bridge -> DDS) ...", flush=True)
        dds, bridge_summary = dds_latency(endpoint, seconds, 1 + os.getpid() % 230)
        dds = dds * 1e3
    finally:
        router.close()

    def fig(a: np.ndarray, q: float) -> float:
        return float(np.percentile(a, q)) if a.size else float("nan")

    rows = [
        ("Zenoh path p50 / p99 / max", f"{fig(base, 50):.3f} / {fig(base, 99):.3f} / {base.max():.3f} ms",
         f"{base.size} answers (baseline: controller alone)"),
        ("DDS path p50 / p99 / max", f"{fig(dds, 50):.3f} / {fig(dds, 99):.3f} / {dds.max():.3f} ms",
         f"{dds.size} answers"),
        ("DDS / Zenoh p50", f"{fig(dds, 50) / fig(base, 50):.2f} x", "what the bridge's two hops cost"),
        ("DDS p99 / robot period", f"{fig(dds, 99) / 2.0:.2f} x", "2 ms at 500 Hz"),
    ]
    m = re.search(r"latency state->command p50 ([\d.]+) ms p99 ([\d.]+) ms", bridge_summary)
    if m:
        rows.append(("inside the bridge p50 / p99", f"{float(m[1]):.3f} / {float(m[2]):.3f} ms",
                     "state in on DDS -> its command out on DDS"))
    print(table(rows, "LowState -> LowCmd latency, real processes on loopback"))
    return 0

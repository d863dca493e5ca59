"""``ddc bench loop``: the control loop over real Zenoh between real processes, measured in one run.

- Realtime latency: this process plays the robot — it publishes `LowState` at 500 Hz to a real
  ``ddc control`` process and timestamps the `LowCmd` that answers each state (the controller echoes the
  state's tick in ``reserve[0]``). Figures: p50 / p99 / max in ms, against the robot's 2 ms period.
- Lockstep throughput: a real ``ddc sim --mode lockstep`` worker with K envs and a real lockstep
  controller run free for N ticks; control ticks/s and env-ticks/s, as a ratio of the raw ``mj_step``
  limit (raw steps/s ÷ 4 steps per tick) measured in the same run.
- Controller compute per tick, in process: observation (incl. the on-board dynamic-CoM) + policy.
"""

from __future__ import annotations

import itertools
import pathlib
import tempfile
import threading
import time
from typing import Any

import numpy as np

from ddc.robot.g1 import CONTROL_PERIOD
from ddc.runtime.spawn import spawn_role, stop_role
from ddc.tools.bench.model import mj_step_rate
from ddc.tools.bench.timing import per_call_seconds, table


def _wait(cond: Any, timeout: float = 60.0) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if cond():
            return True
        time.sleep(0.02)
    return bool(cond())


def realtime_latency(session: Any, endpoint: str, seconds: float) -> np.ndarray:
    """Latencies (s) from publishing a LowState to receiving the LowCmd that answers it."""
    from ddc.runtime.topics import Node
    from ddc.schemas import crc
    from ddc.sim_worker.env import SimEnv

    proc = spawn_role(("control", "--mode", "realtime", "--robot", "bench", "--policy", "hold",
                       "--autostart", "--safety.ramp-time", "0.2", "--report-every", "0"), endpoint)
    try:
        node = Node(session, robot="bench")
        sent: dict[int, float] = {}
        got: dict[int, float] = {}
        lock = threading.Lock()

        def on_cmd(cmd: Any) -> None:
            t = time.perf_counter()
            tick = int(cmd.reserve[0])
            with lock:
                got.setdefault(tick, t)

        node.subscribe("lowcmd", on_cmd)
        env = SimEnv()
        base = env.lowstate()
        period = 0.002
        tick = 0
        warm = time.perf_counter() + 60.0
        # warm up until the controller answers, then measure
        measuring_from = None
        t_next = time.perf_counter()
        end = None
        while True:
            now = time.perf_counter()
            if now < t_next:
                time.sleep(max(0.0, t_next - now - 0.0002))
                continue
            t_next += period
            tick += 1
            st = crc.with_crc(base.replace_unchecked(tick=tick))
            t_pub = time.perf_counter()
            node.publish("lowstate", st)
            with lock:
                sent[tick] = t_pub
                answered = len(got)
            if measuring_from is None and answered > 50:
                measuring_from = tick
                end = time.perf_counter() + seconds
            if end is not None and time.perf_counter() >= end:
                break
            if measuring_from is None and time.perf_counter() > warm:
                raise RuntimeError("the controller never answered")
        time.sleep(0.1)
        node.close()
        assert measuring_from is not None
        with lock:
            lat = [got[k] - sent[k] for k in sent if k >= measuring_from and k in got]
        return np.asarray(lat)
    finally:
        stop_role(proc)


def lockstep_rate(session: Any, endpoint: str, k: int, ticks: int) -> float:
    """Control ticks per second of a K-env lockstep worker + controller running free."""
    from ddc.robot import plant
    from ddc.runtime.topics import Node, list_alive
    from ddc.schemas.messages import Episode, Operator

    robot = f"bench{k}"
    sim = spawn_role(("sim", "--mode", "lockstep", "--robot", robot, "--num-envs", str(k)), endpoint)
    ctl = spawn_role(("control", "--mode", "lockstep", "--robot", robot, "--policy", "hold"), endpoint)
    try:
        node = Node(session, robot=robot)
        count = [0, 0.0, 0.0]

        def on_truth(_: Any) -> None:
            count[0] += 1
            if count[0] == 20:
                count[1] = time.perf_counter()
            if count[0] == 20 + ticks:
                count[2] = time.perf_counter()

        node.subscribe("truth_batch", on_truth)
        ok = _wait(lambda: {"sim", "control"} <= {r for r, i in list_alive(session, timeout_s=0.5) if i == robot},
                   timeout=180.0)  # role start-up on a loaded machine
        if not ok:
            raise RuntimeError("lockstep worker/controller did not come up")
        qpos = plant.stand_qpos()
        for env in range(k):
            node.publish("episode", Episode(episode_id=f"b{env}", clip_id="hold", seed=0, support_side="left",
                                            start_frame=0, init_qpos=qpos, env=env))
        if not _wait(lambda: count[2] > 0, timeout=300):
            raise RuntimeError(f"lockstep K={k} stalled after {count[0]} ticks")
        node.publish("operator", Operator(action="shutdown", source="bench"))
        node.close()
        return ticks / (count[2] - count[1])
    finally:
        stop_role(sim)
        stop_role(ctl)


def write_mlp(path: pathlib.Path, hidden: int = 512, *, seed: int = 0, scale: float = 1.0,
              **meta: str) -> None:
    """A random 463 → hidden → hidden → 29 ELU MLP with the project's contract (plus ``meta``), for timing
    and for exercising the ONNX path end to end (written by the one ONNX writer, `ddc.deploy.export`)."""
    from ddc.controller.contract import contract_metadata
    from ddc.controller.obs import ACTOR_LAYOUT
    from ddc.deploy.export import Activation, Affine, Layer, write_onnx

    rng = np.random.default_rng(seed)
    dims = [ACTOR_LAYOUT.dim, hidden, hidden, 29]
    layers: list[Layer] = []
    for i, (a, b) in enumerate(itertools.pairwise(dims)):
        layers.append(Affine(rng.normal(scale=scale / np.sqrt(a), size=(a, b)).astype(np.float32)))
        if i < len(dims) - 2:
            layers.append(Activation("elu"))
    layers.append(Activation("tanh"))
    write_onnx(path, layers, in_dim=dims[0], out_dim=dims[-1], metadata=contract_metadata(ACTOR_LAYOUT, **meta))


def controller_compute(policy: str, *, cpu: bool = False) -> float:
    """Seconds per controller step (validate + observation + policy + LowCmd) for one env, in process (wall
    time, or with ``cpu`` the thread's CPU time: the ONNX runner uses one intra-op thread, this one)."""
    from ddc.controller.core import ControllerCore
    from ddc.controller.policies import load_policy
    from ddc.motions.reference import Reference
    from ddc.sim_worker.env import SimEnv

    env = SimEnv()
    st = env.lowstate()
    core = ControllerCore(policy=load_policy(policy), reference=Reference.hold(frames=300))
    core.on_lowstate(0.0, st)
    core.start_episode(0.0, 0, Reference.hold(frames=300), skip_ramp=True)
    t = [0.0]

    def step() -> None:
        t[0] += CONTROL_PERIOD
        core.on_lowstate(t[0], st)
        core.step(t[0])

    return per_call_seconds(step, number=200, cpu=cpu)


def main(*, seconds: float = 5.0, ticks: int = 300, envs: tuple[int, ...] = (1, 16)) -> int:
    from ddc.runtime.session import ZenohCfg, free_tcp_endpoint, open_session, start_router, wait_for_endpoint

    print("measuring raw mj_step ...", flush=True)
    raw = mj_step_rate(1.0)
    tick_limit = raw / 4.0
    with tempfile.TemporaryDirectory() as tmp:
        onnx_path = pathlib.Path(tmp) / "mlp512.onnx"
        write_mlp(onnx_path)
        comp_hold, comp_hold_wall = controller_compute("hold", cpu=True), controller_compute("hold")
        comp_onnx, comp_onnx_wall = controller_compute(str(onnx_path), cpu=True), controller_compute(str(onnx_path))
    endpoint = free_tcp_endpoint()
    router = start_router(endpoint)
    try:
        assert wait_for_endpoint(endpoint, 20.0)
        with open_session(ZenohCfg(connect=(endpoint,))) as session:
            print(f"realtime latency, {seconds:.0f} s at 500 Hz ...", flush=True)
            lat = realtime_latency(session, endpoint, seconds) * 1e3
            rates = {}
            for k in envs:
                print(f"lockstep K={k}, {ticks} ticks ...", flush=True)
                rates[k] = lockstep_rate(session, endpoint, k, ticks)
    finally:
        router.close()
    rows = [
        ("raw mj_step (same run)", f"{raw:,.0f} steps/s", f"limit {tick_limit:,.0f} env-ticks/s (4 steps per tick)"),
        ("realtime LowState→LowCmd p50", f"{np.percentile(lat, 50):.3f} ms",
         f"{np.percentile(lat, 50) / 2.0:.2f} × the 2 ms period ({lat.size} states)"),
        ("realtime LowState→LowCmd p99", f"{np.percentile(lat, 99):.3f} ms",
         f"{np.percentile(lat, 99) / 2.0:.2f} × 2 ms"),
        ("realtime LowState→LowCmd max", f"{lat.max():.3f} ms", f"{lat.max() / 2.0:.2f} × 2 ms"),
    ]
    for k, r in rates.items():
        rows.append((f"lockstep K={k}", f"{r:,.1f} ticks/s",
                     f"{r * k:,.0f} env-ticks/s = {r * k / tick_limit:.3f} × raw mj_step limit"))
    rows += [
        ("controller compute, hold", f"{comp_hold * 1e6:.0f} µs/tick",
         f"CPU; validate + safety + LowCmd + CRC (wall {comp_hold_wall * 1e6:.0f} µs)"),
        ("controller compute, ONNX 512×512", f"{comp_onnx * 1e6:.0f} µs/tick",
         f"CPU; + 463-d observation (dynamic-CoM) + MLP; {comp_onnx / CONTROL_PERIOD * 100:.1f} % of the 20 ms "
         f"period (wall {comp_onnx_wall * 1e6:.0f} µs)"),
    ]
    print(table(rows, "ddc bench loop — real processes over real Zenoh on loopback (this machine, one run)"))
    return 0

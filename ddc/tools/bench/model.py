"""``ddc bench model``: the plant and the per-message costs, measured in one run.

Figures: raw ``mj_step`` rate of the G1 plant on one core (the physical limit every other speed figure
is a ratio of), the on-board dynamic-CoM reconstruction, the G1 CRC of a LowState, and LowState
encode / decode through the codec.
"""

from __future__ import annotations

import mujoco
import numpy as np

from ddc.tools.bench.timing import per_call_seconds, table


def mj_step_rate(seconds: float = 1.0) -> float:
    """Raw ``mj_step`` steps per second of the plant (standing, default gains), one thread."""
    from ddc.robot import g1, plant

    model = plant.copy_model(plant.PlantCfg(visual_meshes=False))
    data = mujoco.MjData(model)
    data.qpos[:] = plant.stand_qpos()
    idx = plant.plant_index(plant.PlantCfg(visual_meshes=False))
    plant.set_motor_command(model, data, idx, q=g1.DEFAULT_POSE, dq=np.zeros(29), kp=g1.KP * 3,
                            kd=g1.KD * 3, tau=np.zeros(29))
    mujoco.mj_forward(model, data)
    n = max(100, int(seconds * 10000))
    snapshot = (data.qpos.copy(), data.qvel.copy())

    def run() -> None:
        data.qpos[:], data.qvel[:] = snapshot
        for _ in range(n):
            mujoco.mj_step(model, data)

    return n / per_call_seconds(run, number=1, repeat=3)


def run(seconds: float = 1.0) -> list[tuple[str, str, str]]:
    from ddc.controller.dyncom import DynamicCom
    from ddc.schemas import codec, crc
    from ddc.sim_worker.env import SimEnv

    rate = mj_step_rate(seconds)
    env = SimEnv()
    st = env.lowstate()
    dyn = DynamicCom()
    q, dq = np.asarray(st.q[:29], np.float64), np.asarray(st.dq[:29], np.float64)
    gyro, quat = np.asarray(st.imu_gyroscope, np.float64), np.asarray(st.imu_quaternion, np.float64)
    t_dyn = per_call_seconds(lambda: dyn.compute(q, dq, gyro, quat), number=2000)
    t_crc = per_call_seconds(lambda: crc.lowstate_crc(st), number=2000)
    blob = codec.encode(st)
    t_enc = per_call_seconds(lambda: codec.encode(st), number=2000)
    t_dec = per_call_seconds(lambda: codec.decode(blob), number=2000)
    step_us = 1e6 / rate
    return [
        ("raw mj_step", f"{rate:,.0f} steps/s", f"{step_us:.1f} µs/step, one core; 1 control tick = 4 steps"),
        ("dynamic-CoM reconstruction", f"{t_dyn * 1e6:.1f} µs", f"{t_dyn * 1e6 / step_us:.2f} × mj_step"),
        ("LowState CRC32", f"{t_crc * 1e6:.1f} µs", f"{t_crc * 1e6 / step_us:.2f} × mj_step (pack + CRC)"),
        ("LowState encode", f"{t_enc * 1e6:.1f} µs", f"{t_enc * 1e6 / step_us:.2f} × mj_step; {len(blob)} bytes"),
        ("LowState decode", f"{t_dec * 1e6:.1f} µs", f"{t_dec * 1e6 / step_us:.2f} × mj_step (all checks)"),
    ]


def main(seconds: float = 1.0) -> int:
    print(table(run(seconds), "ddc bench model — G1 plant and message costs (this machine, one run)"))
    return 0

"""The simulator's value of the dynamic-CoM state and the true whole-body CoM — simulator-side code the
deployable controller never imports (it lives with the grading, which reads only simulator truth).

- `dyncom_from_sim`: MuJoCo's per-body world positions and world velocities of the body origins (true
  base velocity included), ``rᵂ = c̃ − s``, ``ṙᵂ = dc̃/dt − ds/dt``, rotated into the base frame with the
  true base rotation; it must equal the controller's on-board `controller.dyncom.DynamicCom.compute`
  to numerical precision under the same model and support mask (``ddc check com``,
  tests/controller/test_dyncom.py). The conventions are `controller.dyncom`'s.
- `true_com`: MuJoCo's mass-weighted link CoMs, the one all balance metrics use (never the proxy).
- `onboard_inputs`: the on-board inputs from a MuJoCo state, as the sim worker fills LowState.

MuJoCo is imported when a function is called, not at import.
"""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING, NamedTuple

import numpy as np
import numpy.typing as npt

from ddc.controller.dyncom import (
    DynComResult,
    VecLike,
    cross_rows,
    dyncom_result,
    heading_tilt,
    support_from_heights,
    support_override,
)
from ddc.robot import feet, g1, kinematics

if TYPE_CHECKING:
    import mujoco

    from ddc.robot.plant import PlantIndex

Array = npt.NDArray[np.float64]

@dataclasses.dataclass(frozen=True)
class SimComIndex:
    """Body addresses in a compiled plant for the simulator-side computation, resolved by name once."""

    link_bodies: npt.NDArray[np.int64]
    """MuJoCo body of each link of `kinematics.link_frames`."""
    link_masses: Array
    """URDF mass of each of those links (the proxy's weights; the same as the on-board ones)."""
    root_body: int
    """The pelvis (base) body."""
    foot_bodies: tuple[int, int]
    """The (left, right) ankle-roll bodies that carry the sole centres."""

    @classmethod
    def of(cls, model: mujoco.MjModel) -> SimComIndex:
        import mujoco

        def body(name: str) -> int:
            bid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, name)
            if bid < 0:
                raise ValueError(f"model lacks body {name!r}")
            return int(bid)

        return cls(
            link_bodies=np.array([body(n) for n in kinematics.link_frames()], dtype=np.int64),
            link_masses=np.array(kinematics.link_masses()),
            root_body=body(g1.ROOT_BODY),
            foot_bodies=(body(g1.FOOT_BODIES[0]), body(g1.FOOT_BODIES[1])),
        )


def refresh_kinematics(model: mujoco.MjModel, data: mujoco.MjData) -> None:
    """Recompute what the simulator-side functions read (``xpos``, ``xmat``, ``subtree_com``, ``cvel``)
    from ``qpos``/``qvel`` — a cheaper alternative to ``mj_forward``.

    After ``mj_step`` these fields still describe the state *before* the step; call this (or
    ``mj_forward``) before `dyncom_from_sim`, `proxy_com` or `true_com`.
    """
    import mujoco

    mujoco.mj_kinematics(model, data)
    mujoco.mj_comPos(model, data)
    mujoco.mj_comVel(model, data)


def _point_velocity(data: mujoco.MjData, model: mujoco.MjModel, bodies: npt.ArrayLike,
                    points: Array) -> Array:
    """World linear velocity of world points rigidly attached to ``bodies``.

    ``cvel`` holds each body's (angular, linear) velocity with the linear part taken at the CoM of its
    kinematic tree (``subtree_com[body_rootid]``), so shift it: ``v_p = v + ω × (p − subtree_com)``.
    At a body origin this equals ``mj_objectVelocity(mjOBJ_XBODY, flg_local=0)`` (``mjOBJ_BODY`` would
    give the velocity at the body's CoM instead).
    """
    bodies = np.asarray(bodies, dtype=np.int64)
    cvel = data.cvel[bodies]
    lever = points - data.subtree_com[model.body_rootid[bodies]]
    return np.asarray(cvel[:, 3:] + cross_rows(cvel[:, :3], lever))


def _sole_centres(data: mujoco.MjData, index: SimComIndex) -> Array:
    feet_ = list(index.foot_bodies)
    rot = data.xmat[feet_].reshape(2, 3, 3)
    return np.asarray(data.xpos[feet_] + rot @ np.asarray(feet.SOLE_CENTER_FOOT))


def proxy_com(model: mujoco.MjModel, data: mujoco.MjData,
              index: SimComIndex | None = None) -> tuple[Array, Array]:
    """World position and velocity of the CoM proxy (mass-weighted link origins) from the simulator.

    Reads ``xpos`` and ``cvel``: see `refresh_kinematics`.
    """
    index = index or SimComIndex.of(model)
    m = index.link_masses
    pos = data.xpos[index.link_bodies]
    vel = _point_velocity(data, model, index.link_bodies, pos)
    M = m.sum()
    return m @ pos / M, m @ vel / M


def true_com(model: mujoco.MjModel, data: mujoco.MjData) -> tuple[Array, Array]:
    """World position and velocity of the true whole-body CoM (MuJoCo's mass-weighted link CoMs).

    The one all balance metrics use. Reads ``subtree_com`` and ``cvel`` (see `refresh_kinematics`) and
    runs ``mj_subtreeVel`` (which writes only the ``subtree_*`` velocity fields).
    """
    import mujoco

    root = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, g1.ROOT_BODY)
    mujoco.mj_subtreeVel(model, data)
    return np.array(data.subtree_com[root]), np.array(data.subtree_linvel[root])


def dyncom_from_sim(
    model: mujoco.MjModel,
    data: mujoco.MjData,
    support_weights: VecLike | None = None,
    *,
    index: SimComIndex | None = None,
) -> DynComResult:
    """The simulator value of the dynamic-CoM state: engine body positions and world velocities.

    ``rᵂ = c̃ − s`` and ``ṙᵂ = dc̃/dt − ds/dt`` from the per-body world positions and origin velocities
    (the true base velocity included), rotated into the base frame with the true base rotation (and
    into H as on board). Reads ``xpos``, ``xmat``, ``subtree_com``, ``cvel``: see `refresh_kinematics`.

    Args:
        model: the compiled plant.
        data: its state, kinematics up to date.
        support_weights: (left, right) contact weights; None applies the same gravity-aligned support
            rule as on board, to the simulator's geometry.
        index: precomputed body addresses (`SimComIndex.of(model)`), to skip the name look-ups.

    Returns:
        A `DynComResult` with the same meaning as `DynamicCom.compute`'s.
    """
    index = index or SimComIndex.of(model)
    c_w, cdot_w = proxy_com(model, data, index)
    soles = _sole_centres(data, index)
    sole_vel = _point_velocity(data, model, list(index.foot_bodies), soles)
    base = index.root_body
    p_b = np.array(data.xpos[base])
    R = np.array(data.xmat[base]).reshape(3, 3)
    foot_height = soles[:, 2] - p_b[2]
    weights, mode = (
        support_from_heights(foot_height) if support_weights is None else support_override(support_weights)
    )
    s_w = weights @ soles
    sdot_w = weights @ sole_vel
    r_b = R.T @ (c_w - s_w)
    rdot_b = R.T @ (cdot_w - sdot_w)
    return dyncom_result(r_b, rdot_b, heading_tilt(R), weights, mode, R.T @ (c_w - p_b), foot_height)


class OnboardInputs(NamedTuple):
    """What the robot's LowState gives `DynamicCom.compute`."""

    q: Array
    """(29,) joint positions."""
    dq: Array
    """(29,) joint velocities."""
    gyro: Array
    """(3,) base angular velocity in the pelvis/IMU frame."""
    imu_quat: Array
    """(4,) base orientation, w x y z."""


def onboard_inputs(data: mujoco.MjData, index: PlantIndex | None = None) -> OnboardInputs:
    """The on-board inputs from a MuJoCo state, as the sim worker fills LowState (noise-free).

    The IMU frame is aligned with the pelvis, so the gyro is the free joint's angular velocity
    ``qvel[3:6]`` (MuJoCo gives it in the body frame) and the IMU quaternion is ``qpos[3:7]``.
    """
    qpos, qvel = data.qpos, data.qvel
    if index is None:
        q, dq = qpos[7:7 + g1.NUM_DOF], qvel[6:6 + g1.NUM_DOF]
    else:
        q, dq = qpos[index.qpos_adr], qvel[index.dof_adr]
    return OnboardInputs(q=np.array(q), dq=np.array(dq), gyro=np.array(qvel[3:6]),
                         imu_quat=np.array(qpos[3:7]))

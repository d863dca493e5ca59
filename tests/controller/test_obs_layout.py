"""The observation builder against a plain, term-by-term construction of docs/robot.md §7's layout; the batched
privileged block against the builder's critic; the observation-variant masks."""

from __future__ import annotations

import numpy as np
import pytest

from ddc.controller.dyncom import DynamicCom
from ddc.controller.obs import (
    ACTOR_LAYOUT,
    CRITIC_LAYOUT,
    OBS_VARIANTS,
    ObservationBuilder,
    Privileged,
    Proprio,
    actor_mask,
    critic_from_actor,
    privileged_obs,
)
from ddc.motions.reference import FUTURE_OFFSETS, Reference
from ddc.robot import g1
from ddc.robot.kinematics import quat_wxyz_to_matrix


def unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v)


def rz(a: float) -> np.ndarray:
    return np.array([[np.cos(a), -np.sin(a), 0.0], [np.sin(a), np.cos(a), 0.0], [0.0, 0.0, 1.0]])


def six(R: np.ndarray) -> np.ndarray:
    return np.concatenate([R[:, 0], R[:, 1]])


def random_reference(rng: np.random.Generator, T: int = 40) -> Reference:
    return Reference(joint_pos=rng.normal(size=(T, 29)) * 0.2, joint_vel=rng.normal(size=(T, 29)),
                     root_quat=np.stack([unit(rng.normal(size=4)) for _ in range(T)]),
                     root_pos=rng.normal(size=(T, 3)), support=rng.integers(0, 2, (T, 2)).astype(float))


def plain_shared(ref: Reference, p: Proprio, frame: int, prev: np.ndarray, yaw: float) -> np.ndarray:
    """The 459 shared terms written out one by one from the docs."""
    f = min(max(frame, 0), ref.num_frames - 1)
    R = quat_wxyz_to_matrix(unit(p.quat))
    R_ref = rz(yaw) @ quat_wxyz_to_matrix(ref.root_quat[f])
    fut = [min(max(frame + k, 0), ref.num_frames - 1) for k in FUTURE_OFFSETS]
    return np.concatenate([
        p.gyro, p.q - g1.DEFAULT_POSE, p.dq, prev, R.T @ [0.0, 0.0, -1.0], ref.joint_pos[f] - g1.DEFAULT_POSE,
        ref.joint_vel[f], six(R.T @ R_ref), ref.support[f],
        *[np.concatenate([ref.joint_pos[k] - g1.DEFAULT_POSE, ref.joint_vel[k]]) for k in fut],
        *[ref.support[k] for k in fut]])


@pytest.mark.parametrize("frame", [-3, 0, 7, 39, 45])
def test_builder_matches_the_term_by_term_layout(frame: int) -> None:
    rng = np.random.default_rng(frame + 10)
    ref = random_reference(rng)
    b = ObservationBuilder(reference=ref)
    p = Proprio(q=rng.normal(size=29) * 0.3, dq=rng.normal(size=29), gyro=rng.normal(size=3),
                quat=unit(rng.normal(size=4)))
    b.reset(ref, p, 2)
    a = rng.normal(size=29)
    b.record_action(a)
    dyn = DynamicCom().compute(p.q, p.dq, p.gyro, p.quat).obs
    shared = plain_shared(ref, p, frame, a, b.yaw_offset)
    np.testing.assert_allclose(b.actor(p, frame), np.concatenate([dyn, shared]).astype(np.float32), atol=1e-6)

    priv = Privileged(base_pos=rng.normal(size=3), base_quat=unit(rng.normal(size=4)),
                      base_lin_vel=rng.normal(size=3), com_pos=rng.normal(size=3) + [0, 0, 1.0],
                      com_vel=rng.normal(size=3), body_pos=rng.normal(size=(14, 3)),
                      body_quat=np.stack([unit(rng.normal(size=4)) for _ in range(14)]),
                      support_center=rng.normal(size=3) * 0.1)
    R = quat_wxyz_to_matrix(priv.base_quat)
    Rh = rz(np.arctan2(R[1, 0], R[0, 0]))
    omega0 = np.sqrt(9.81 / max(priv.com_pos[2] - priv.support_center[2], 0.05))
    xcom = (Rh.T @ (priv.com_pos + priv.com_vel / omega0 - priv.support_center))[:2]
    f = min(max(frame, 0), ref.num_frames - 1)
    want = np.concatenate([
        shared, xcom, R.T @ priv.base_lin_vel, *[R.T @ (x - priv.base_pos) for x in priv.body_pos],
        *[six(R.T @ quat_wxyz_to_matrix(q)) for q in priv.body_quat],
        R.T @ (rz(b.yaw_offset) @ ref.root_pos[f] - priv.base_pos)])
    critic = b.critic(p, frame, priv)
    assert critic.shape == (CRITIC_LAYOUT.dim,)
    np.testing.assert_allclose(critic, want.astype(np.float32), atol=1e-5)
    # the batched path the trainer's environment takes gives the same critic
    block = privileged_obs(base_pos=priv.base_pos[None], base_quat=priv.base_quat[None],
                           base_lin_vel=priv.base_lin_vel[None], com_pos=priv.com_pos[None],
                           com_vel=priv.com_vel[None], body_pos=priv.body_pos[None], body_quat=priv.body_quat[None],
                           support_center=priv.support_center[None], ref_root_pos=b.ref_root_position(frame)[None])
    np.testing.assert_array_equal(critic_from_actor(b.actor(p, frame)[None], block)[0], critic)


def test_reference_tables_follow_a_new_reference_and_anchor() -> None:
    rng = np.random.default_rng(0)
    ref_a, ref_b = random_reference(rng), random_reference(rng)
    b = ObservationBuilder(reference=ref_a)
    p = Proprio(q=np.zeros(29), dq=np.zeros(29), gyro=np.zeros(3), quat=np.array([1.0, 0, 0, 0]))
    first = b.actor(p, 5)
    b.reference = ref_b  # the controller swaps references this way between episodes
    assert not np.array_equal(b.actor(p, 5), first)
    np.testing.assert_array_equal(b.actor(p, 5)[4:], plain_shared(ref_b, p, 5, np.zeros(29), 0.0).astype(np.float32))
    b.yaw_offset = 0.4
    np.testing.assert_allclose(b.actor(p, 5)[4:], plain_shared(ref_b, p, 5, np.zeros(29), 0.4), atol=1e-6)


def test_actor_masks() -> None:
    sl = ACTOR_LAYOUT.slices()
    assert actor_mask().all()
    assert set(OBS_VARIANTS) == {"full", "no_future", "static_com", "no_com"}
    m = actor_mask("static_com")
    assert m[sl["dyn_com"]].tolist() == [1, 1, 0, 0] and m.sum() == ACTOR_LAYOUT.dim - 2
    m = actor_mask("no_future")
    assert not m[sl["future_command"]].any() and not m[sl["future_support"]].any() and m.sum() == 163
    with pytest.raises(ValueError, match="unknown observation variant"):
        actor_mask("nope")

"""`Reference`: what a controller tracks — shapes checked, frames clamped, the hold reference, a clip's."""

from __future__ import annotations

import numpy as np
import pytest

from ddc.motions.clip import Clip
from ddc.motions.reference import FPS, Reference, resolve_reference
from ddc.robot import g1


def arrays(t: int) -> dict[str, np.ndarray]:
    return {"joint_pos": np.zeros((t, g1.NUM_DOF)), "joint_vel": np.zeros((t, g1.NUM_DOF)),
            "root_quat": np.tile([1.0, 0, 0, 0], (t, 1)), "root_pos": np.zeros((t, 3)), "support": np.ones((t, 2))}


def test_shapes_and_values_are_checked_with_the_field_named() -> None:
    Reference(**arrays(3))
    bad = arrays(3) | {"root_quat": np.zeros((3, 3))}
    with pytest.raises(ValueError, match=r"root_quat has shape \(3, 3\), expected \(3, 4\)"):
        Reference(**bad)
    nan = arrays(3)
    nan["joint_vel"][1, 4] = np.nan
    with pytest.raises(ValueError, match="joint_vel contains NaN"):
        Reference(**nan)
    with pytest.raises(ValueError, match="no frames"):
        Reference(**arrays(0))


def test_clamp_holds_the_first_and_last_frame() -> None:
    ref = Reference(**arrays(5))
    assert [ref.clamp(f) for f in (-3, 0, 4, 5, 100)] == [0, 0, 4, 4, 4]
    assert ref.num_frames == 5 and FPS == 50


def test_hold_is_the_default_pose_in_double_support() -> None:
    ref = Reference.hold(frames=2)
    np.testing.assert_array_equal(ref.joint_pos, np.tile(g1.DEFAULT_POSE, (2, 1)))
    np.testing.assert_array_equal(ref.support, np.ones((2, 2)))
    assert not ref.joint_vel.any() and ref.clip_id == "hold"
    for name in ("hold", "stand", ""):
        assert resolve_reference(name).clip_id == "hold"


def test_a_clips_reference_is_typed_and_carries_its_frames() -> None:
    t = 6
    rng = np.random.default_rng(3)
    joint_pos = g1.DEFAULT_POSE + 0.01 * rng.normal(size=(t, g1.NUM_DOF))
    support = np.ones((t, 2), np.uint8)
    support[2:4, 1] = 0
    clip = Clip(root_pos=np.tile([0.0, 0, 0.75], (t, 1)), root_quat=np.tile([1.0, 0, 0, 0], (t, 1)),
                joint_pos=joint_pos, support=support, ss_window=(2, 4), meta={"clip_id": "c0"})
    ref = clip.reference()
    assert isinstance(ref, Reference)
    assert ref.ss_window == (2, 4) and ref.support.dtype == np.float64
    np.testing.assert_array_equal(ref.joint_pos, joint_pos)
    np.testing.assert_array_equal(ref.support[:, 1], [1, 1, 0, 0, 1, 1])
    # the frame form clamps like a look-ahead needs
    np.testing.assert_array_equal(clip.reference(t + 3).joint_pos, joint_pos[-1])


def test_keypoint_only_derive_is_derived_bit_for_bit() -> None:
    """`derive_keypoints` (what a scorer's episode needs) gives `Clip.derived`'s keypoints and first-frame
    qvel exactly, on a moving, turning root (a wrong difference or FK frame would show in the bits)."""
    from ddc.motions.clip import derive_keypoints

    t = 7
    rng = np.random.default_rng(5)
    yaw = 0.3 * np.arange(t) / t
    quat = np.stack([np.cos(yaw / 2), 0.02 * rng.normal(size=t), 0.02 * rng.normal(size=t), np.sin(yaw / 2)], axis=1)
    quat /= np.linalg.norm(quat, axis=1, keepdims=True)

    def make() -> Clip:
        return Clip(root_pos=np.array([0.0, 0, 0.75]) + 0.01 * rng.normal(size=(t, 3)), root_quat=quat,
                    joint_pos=g1.DEFAULT_POSE + 0.05 * rng.normal(size=(t, g1.NUM_DOF)),
                    support=np.ones((t, 2), np.uint8), ss_window=(2, 4), meta={"clip_id": "c1"})

    clip = make()
    kp, qvel = derive_keypoints(clip)
    assert "derived" not in vars(clip)  # nothing else was derived on the way
    assert kp.shape == (t, len(g1.KEYPOINT_BODIES), 3) and qvel.shape == (35,)
    assert kp.tobytes() == clip.derived.keypoint_pos.tobytes()
    assert qvel.tobytes() == clip.qvel(0).tobytes()
    assert np.any(qvel[:6] != 0.0)  # the root does move

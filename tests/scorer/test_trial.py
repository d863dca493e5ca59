"""`Trial`: stacking SimTruth samples and validating shapes, windows and values."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from ddc.schemas.messages import NUM_CRITIC_BODIES, SimTruth
from ddc.scorer.trial import ARRAY_FIELDS, Trial
from tests.support.synthetic import MASS, NOMINAL_BASE_HEIGHT, build, standing_fields


def truths_of(kw: dict, *, episode: str = "ep0") -> list[SimTruth]:
    out = []
    for t in range(len(kw["com_pos"])):
        out.append(
            SimTruth(
                sim_time=t * 0.02,
                tick=t,
                com_pos=kw["com_pos"][t].copy(),
                com_vel=kw["com_vel"][t].copy(),
                base_pos=kw["base_pos"][t].copy(),
                base_quat=kw["base_quat"][t].copy(),
                base_lin_vel=np.zeros(3),
                base_ang_vel=np.zeros(3),
                body_pos=np.zeros((NUM_CRITIC_BODIES, 3)),
                body_quat=np.tile([1.0, 0.0, 0.0, 0.0], (NUM_CRITIC_BODIES, 1)),
                keypoint_pos=kw["keypoint_pos"][t].copy(),
                foot_force_z=kw["foot_force_z"][t].copy(),
                foot_pos=kw["foot_pos"][t].copy(),
                foot_quat=kw["foot_quat"][t].copy(),
                qpos=kw["qpos"][t].copy(),
                qvel=kw["qvel"][t].copy(),
                episode_id=episode,
            )
        )
    return out


def test_array_fields_are_the_dataclass_fields() -> None:
    names = [f.name for f in dataclasses.fields(Trial)]
    assert list(ARRAY_FIELDS) == names[: len(ARRAY_FIELDS)]


def test_from_truths_stacks_every_field() -> None:
    kw = standing_fields(12, support_side="right", yaw=0.3, window=(2, 10))
    kw["com_vel"][:, 0] = np.linspace(0, 1, 12)
    trial = Trial.from_truths(
        truths_of(kw),
        kw["ref_keypoint_pos"],
        support_side="right",
        ss_window=(2, 10),
        nominal_base_height=NOMINAL_BASE_HEIGHT,
        mass=MASS,
        clip_id="c7",
        seed=3,
        policy="ddc",
    )
    want = build(kw)
    for name in ARRAY_FIELDS:
        np.testing.assert_array_equal(getattr(trial, name), getattr(want, name), err_msg=name)
    assert (trial.n_ticks, trial.stance, trial.swing, trial.ss_window) == (12, 1, 0, (2, 10))
    assert (trial.clip_id, trial.seed, trial.policy, trial.mass) == ("c7", 3, "ddc", MASS)
    assert trial.window_s == pytest.approx(0.16)


def test_from_truths_takes_the_model_mass_by_default() -> None:
    from ddc.robot.kinematics import total_mass

    kw = standing_fields(3)
    trial = Trial.from_truths(
        truths_of(kw), kw["ref_keypoint_pos"], support_side="left", ss_window=(0, 3), nominal_base_height=0.75
    )
    assert trial.mass == pytest.approx(total_mass())


def test_from_truths_rejects_bad_sequences() -> None:
    kw = standing_fields(6)
    args = {"support_side": "left", "ss_window": (0, 6), "nominal_base_height": 0.75, "mass": MASS}
    truths = truths_of(kw)
    with pytest.raises(ValueError, match="consecutive"):
        Trial.from_truths([*truths[:2], *truths[3:]], kw["ref_keypoint_pos"][:5], **args)
    with pytest.raises(ValueError, match="episodes"):
        Trial.from_truths(truths[:3] + truths_of(kw, episode="ep1")[3:], kw["ref_keypoint_pos"], **args)
    with pytest.raises(ValueError, match="ref_keypoint_pos"):
        Trial.from_truths(truths, kw["ref_keypoint_pos"][:5], **args)
    with pytest.raises(ValueError, match="no SimTruth"):
        Trial.from_truths([], kw["ref_keypoint_pos"], **args)
    with pytest.raises(ValueError, match="dt"):
        Trial.from_truths(truths, kw["ref_keypoint_pos"], dt=0.01, **args)


@pytest.mark.parametrize(
    ("change", "match"),
    [
        ({"com_pos": np.zeros((10, 2))}, r"com_pos: expected shape \(T, 3\)"),
        ({"keypoint_pos": np.zeros((10, 11, 3))}, "keypoint_pos"),
        ({"qvel": np.zeros((9, 35))}, "9 ticks"),
        ({"foot_force_z": np.full((10, 2), np.nan)}, "non-finite"),
        ({"base_quat": np.zeros((10, 4)) + 0.9}, "unit"),
        ({"ss_window": (5, 5)}, "ss_window"),
        ({"ss_window": (0, 11)}, "ss_window"),
        ({"ss_window": (-1, 4)}, "ss_window"),
        ({"support_side": "both"}, "support_side"),
        ({"mass": 0.0}, "mass"),
        ({"nominal_base_height": -1.0}, "nominal_base_height"),
        ({"dt": 0.0}, "dt"),
    ],
)
def test_validation(change: dict, match: str) -> None:
    kw = standing_fields(10)
    kw.update(change)
    with pytest.raises((ValueError, TypeError), match=match):
        build(kw)


def test_arrays_are_read_only_copies() -> None:
    kw = standing_fields(5)
    trial = build(kw)
    kw["com_pos"][:] = 99.0
    assert trial.com_pos[0, 2] != 99.0
    assert trial.com_pos.dtype == np.float64
    with pytest.raises(ValueError, match="read-only"):
        trial.com_pos[0, 0] = 1.0

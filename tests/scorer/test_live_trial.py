"""`LiveTrial`: a realtime stack's truths paired with the controller's frames give the trial the lockstep
scorer would grade, scored by the same `score_trial`; the fall is seen as it happens."""

from __future__ import annotations

import json
from typing import Any

import numpy as np
import pytest

from ddc.motions.dataset import ClipEpisode
from ddc.schemas.messages import SimTruth
from ddc.scorer.live_trial import LiveTrial
from ddc.scorer.metrics import score_trial
from tests.support import synthetic

T = 60
OFFSET = 137  # the sim's tick of reference frame 0 (its clock started long before the policy)


def fields(**kw: Any) -> dict[str, Any]:
    f = synthetic.standing_fields(T, window=(10, 50))
    f.update(kw)
    return f


def truths(f: dict[str, Any], ticks: range) -> dict[int, SimTruth]:
    out = {}
    for tick in ticks:
        i = tick - OFFSET
        j = min(max(i, 0), T - 1)  # before / after the clip: the first / last pose
        out[tick] = SimTruth(
            sim_time=tick * 0.02, tick=tick, com_pos=f["com_pos"][j], com_vel=f["com_vel"][j],
            base_pos=f["base_pos"][j], base_quat=f["base_quat"][j], base_lin_vel=np.zeros(3), base_ang_vel=np.zeros(3),
            body_pos=np.zeros((14, 3)), body_quat=np.tile([1.0, 0, 0, 0], (14, 1)), keypoint_pos=f["keypoint_pos"][j],
            foot_force_z=f["foot_force_z"][j], foot_pos=f["foot_pos"][j], foot_quat=f["foot_quat"][j],
            qpos=f["qpos"][j], qvel=f["qvel"][j], episode_id="")
    return out


def episode(f: dict[str, Any]) -> ClipEpisode:
    return ClipEpisode(clip_id="synthetic", clip_class="P2F0", support_side=f["support_side"],
                       init_qpos=f["qpos"][0], init_qvel=f["qvel"][0], ref_keypoint_pos=f["ref_keypoint_pos"],
                       ss_window=f["ss_window"])


def live_of(f: dict[str, Any], *, frame_at: int = 3, skip: int | None = None) -> LiveTrial:
    live = LiveTrial(episode(f), policy="scripted", nominal_base_height=synthetic.NOMINAL_BASE_HEIGHT,
                     mass=synthetic.MASS)
    stream = truths(f, range(OFFSET - 40, OFFSET + T + 10))
    for tick, truth in stream.items():
        if tick == skip:
            continue
        live.on_truth(truth)
        live.on_truth(truth)  # a duplicate is ignored
        if tick == OFFSET + frame_at:
            live.on_frame(frame_at)  # the controller says: frame 3 now
    return live


def test_the_live_trial_is_the_lockstep_trial_and_scores_the_same() -> None:
    f = fields()
    live = live_of(f)
    assert live.start_tick == OFFSET and live.complete and live.played and live.fall_frame is None
    want = score_trial(synthetic.build(f))
    got = live.metrics()
    assert json.dumps(got.to_dict(), sort_keys=True) == json.dumps(want.to_dict(), sort_keys=True)


def test_a_fall_is_seen_at_its_frame_and_fails_the_trial() -> None:
    f = fields()
    f["base_pos"][25:, 2] = 0.2  # the pelvis drops below half the reference's at frame 25
    live = live_of(f)
    assert live.fall_frame == 25
    m = live.metrics()
    assert m.fall and m.tier.value == "failure" and m.fall_time_s == pytest.approx(25 * 0.02)


def test_missing_truths_and_a_policy_that_never_ran_are_refused() -> None:
    f = fields()
    with pytest.raises(ValueError, match=r"1 of 60 frames have no SimTruth .*frame 30"):
        live_of(f, skip=OFFSET + 30).trial()
    idle = LiveTrial(episode(f), mass=synthetic.MASS)
    for truth in truths(f, range(0, 10)).values():
        idle.on_truth(truth)
    assert not idle.started and idle.frames_seen == 0
    with pytest.raises(ValueError, match="never ran"):
        idle.trial()

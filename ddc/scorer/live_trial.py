"""A benchmark trial recorded as it happens: a realtime stack's `SimTruth` stream, paired with the frames
the controller tracks, turned into a `Trial` and scored by the metric suite once the clip has played.

The lockstep scorer knows that tick ``t`` pairs with reference frame ``t`` (the episode starts at the
clip's first frame). A live stack does not: the sim's tick counts from its own start, and the policy
takes over whenever the operator says so. `LiveTrial` learns the pairing from the controller's status
(``ControlStatus.frame`` while in ``policy``): the truth tick seen last when frame ``f`` is reported is
frame ``f``'s tick, so frame 0 is at ``tick - f``. In between it answers what a watching person asks —
is the robot down now (`fallen`, the scorer's own fall rule), and, once the clip is over, which tier
(`metrics`, the scorer's `score_trial`). Pure: no Zenoh, no MuJoCo.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from ddc.scorer.metrics import DEFAULT_CFG, PELVIS_KEYPOINT, MetricCfg, TrialMetrics, fallen, score_trial
from ddc.scorer.trial import Trial

if TYPE_CHECKING:
    from ddc.motions.dataset import ClipEpisode
    from ddc.schemas.messages import SimTruth

__all__ = ["LiveTrial"]


class LiveTrial:
    """The truths of one clip played live, aligned to its reference frames.

    Args:
        episode: the clip (initial state, reference keypoints, support side, single-support window).
        policy: the policy's name, carried into the metrics.
        nominal_base_height: pelvis height of the nominal stand, m (recorded in the `Trial`).
        mass: whole-body mass, kg (None: the G1 model's).
        cfg: the metric constants.
        keep: truths kept before the pairing is known, in ticks (a bounded look-back).
    """

    def __init__(self, episode: ClipEpisode, *, policy: str = "", nominal_base_height: float = 0.757,
                 mass: float | None = None, cfg: MetricCfg = DEFAULT_CFG, keep: int = 500) -> None:
        self.episode = episode
        self.policy = policy
        self.nominal_base_height = nominal_base_height
        self.mass = mass
        self.cfg = cfg
        self.keep = keep
        self.start_tick: int | None = None
        """The truth tick of reference frame 0 (None until the controller reports a frame)."""
        self.fall_frame: int | None = None
        """First frame at which the robot was fallen (anywhere in the clip), or None."""
        self._truths: dict[int, SimTruth] = {}
        self._latest: int | None = None
        self._ref_pelvis = episode.ref_keypoint_pos[:, PELVIS_KEYPOINT, 2]

    @property
    def num_frames(self) -> int:
        return self.episode.num_frames

    def on_truth(self, truth: SimTruth) -> None:
        """One `SimTruth` sample of the stack (any order; duplicates are ignored)."""
        tick = int(truth.tick)
        self._latest = tick if self._latest is None else max(self._latest, tick)
        self._truths.setdefault(tick, truth)
        if self.start_tick is None:
            for old in [t for t in self._truths if t < self._latest - self.keep]:
                del self._truths[old]
        else:
            self._check_fall(tick - self.start_tick, truth)

    def on_frame(self, frame: int) -> None:
        """The controller tracks reference frame ``frame`` now; the first call fixes the pairing."""
        if self.start_tick is not None or self._latest is None:
            return
        self.start_tick = self._latest - max(int(frame), 0)
        end = self.start_tick + self.num_frames
        self._truths = {t: s for t, s in self._truths.items() if self.start_tick <= t < end}
        for t in sorted(self._truths):
            self._check_fall(t - self.start_tick, self._truths[t])

    def _check_fall(self, frame: int, truth: SimTruth) -> None:
        if self.fall_frame is not None or not 0 <= frame < self.num_frames:
            return
        if bool(fallen(truth.base_pos[2], truth.base_quat, self._ref_pelvis[frame], self.cfg)):
            self.fall_frame = frame

    @property
    def started(self) -> bool:
        return self.start_tick is not None

    @property
    def frames_seen(self) -> int:
        """Frames of the clip with a truth so far."""
        if self.start_tick is None:
            return 0
        end = self.start_tick + self.num_frames
        return sum(1 for t in self._truths if self.start_tick <= t < end)

    @property
    def complete(self) -> bool:
        """Every frame of the clip has its truth."""
        return self.frames_seen == self.num_frames

    @property
    def played(self) -> bool:
        """The stack is past the clip's last frame (some truths may be missing)."""
        return self.start_tick is not None and self._latest is not None and \
            self._latest >= self.start_tick + self.num_frames - 1

    def trial(self) -> Trial:
        """The recorded trial, ready for the metric suite.

        Raises:
            ValueError: the pairing is unknown yet, or truths of some frames are missing (the clip has not
                played to its end, or samples were dropped on the way).
        """
        if self.start_tick is None:
            raise ValueError("the policy never ran: no reference frame was reported, so there is no trial")
        ticks = range(self.start_tick, self.start_tick + self.num_frames)
        missing = [t - self.start_tick for t in ticks if t not in self._truths]
        if missing:
            raise ValueError(f"{len(missing)} of {self.num_frames} frames have no SimTruth "
                             f"(first missing: frame {missing[0]}); the trial cannot be scored")
        ep = self.episode
        return Trial.from_truths([self._truths[t] for t in ticks], ep.ref_keypoint_pos,
                                 support_side=ep.support_side, ss_window=ep.ss_window,
                                 nominal_base_height=self.nominal_base_height, mass=self.mass,
                                 clip_id=ep.clip_id, policy=self.policy)

    def metrics(self) -> TrialMetrics:
        """The benchmark's metrics and tier of the recorded trial (`score_trial`)."""
        return score_trial(self.trial(), self.cfg)

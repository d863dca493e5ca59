"""Building robot messages from joint-level targets (the 29 used motor slots of the 35)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import numpy.typing as npt

from ddc.schemas import crc
from ddc.schemas.messages import NUM_DOF, NUM_MOTORS, LowCmd, LowCmdBatch


def lowcmd_from_targets(q: npt.ArrayLike, dq: npt.ArrayLike, kp: npt.ArrayLike, kd: npt.ArrayLike,
                        tau: npt.ArrayLike, *, mode_machine: int, enable: bool = True,
                        reserve: npt.NDArray[np.uint32] | None = None, with_crc: bool = True) -> LowCmd:
    """A LowCmd (CRC set) from 29-joint targets; unused slots 29–34 are disabled and zero."""
    def slots(values: npt.ArrayLike) -> npt.NDArray[np.float32]:
        out = np.zeros(NUM_MOTORS, np.float32)
        out[: NUM_DOF] = np.asarray(values, dtype=np.float64)
        return out

    mode = np.zeros(NUM_MOTORS, np.uint8)
    mode[: NUM_DOF] = 1 if enable else 0
    msg = LowCmd.make_unchecked(
        mode_pr=0, mode_machine=int(mode_machine), mode=mode, q=slots(q), dq=slots(dq), tau=slots(tau),
        kp=slots(kp), kd=slots(kd), motor_reserve=np.zeros(NUM_MOTORS, np.uint32),
        reserve=np.zeros(4, np.uint32) if reserve is None else np.asarray(reserve, np.uint32).copy(), crc=0,
    )
    return crc.with_crc(msg) if with_crc else msg


def lowcmd_batch_from_targets(q: npt.ArrayLike, dq: npt.ArrayLike, kp: npt.ArrayLike, kd: npt.ArrayLike,
                              tau: npt.ArrayLike, *, mode_machine: Sequence[int] | npt.ArrayLike,
                              enable: Sequence[bool] | npt.ArrayLike, reserve: npt.ArrayLike) -> LowCmdBatch:
    """A `LowCmdBatch` (CRCs set) from (K, 29) targets, per-env ``mode_machine`` / ``enable`` and (K, 4)
    ``reserve`` words: the same bytes as K `lowcmd_from_targets` commands stacked, built at once."""
    qs = [np.asarray(a, dtype=np.float64) for a in (q, dq, kp, kd, tau)]
    k = qs[0].shape[0]

    def slots(values: npt.NDArray[np.float64]) -> npt.NDArray[np.float32]:
        if values.shape != (k, NUM_DOF):
            raise ValueError(f"targets must be (K, {NUM_DOF}) = ({k}, {NUM_DOF}), got {values.shape}")
        out = np.zeros((k, NUM_MOTORS), np.float32)
        out[:, :NUM_DOF] = values
        return out

    q_, dq_, kp_, kd_, tau_ = (slots(a) for a in qs)
    mode = np.zeros((k, NUM_MOTORS), np.uint8)
    mode[:, :NUM_DOF] = np.asarray(enable, dtype=bool).reshape(k, 1)
    words = np.array(reserve, dtype=np.uint32).reshape(k, 4)
    msg = LowCmdBatch.make_unchecked(
        mode_pr=np.zeros(k, np.uint8), mode_machine=np.asarray(mode_machine, dtype=np.int64).astype(np.uint8),
        mode=mode, q=q_, dq=dq_, tau=tau_, kp=kp_, kd=kd_, motor_reserve=np.zeros((k, NUM_MOTORS), np.uint32),
        reserve=words, crc=np.zeros(k, np.uint32),
    )
    return crc.with_crc(msg)


LOCKSTEP_TICK_WORD = 0
"""In lockstep, ``reserve[0]`` of a LowState carries the env's control tick and a LowCmd echoes it."""
LOCKSTEP_EPOCH_WORD = 1
"""In lockstep, ``reserve[1]`` carries the env's episode epoch (resets so far); a LowCmd echoes it.

The real robot ignores the reserve words; in lockstep they let the sim worker refuse a command computed
from an older state (after a reset), which keeps every trajectory bit-identical."""


def lockstep_stamp(tick: int, epoch: int) -> npt.NDArray[np.uint32]:
    """The reserve words that stamp a lockstep message."""
    words = np.zeros(4, np.uint32)
    words[LOCKSTEP_TICK_WORD] = tick & 0xFFFFFFFF
    words[LOCKSTEP_EPOCH_WORD] = epoch & 0xFFFFFFFF
    return words

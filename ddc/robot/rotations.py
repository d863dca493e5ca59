"""Rotations of w x y z quaternions (MuJoCo's order), once for every room; plain numpy, no pinocchio."""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

__all__ = ["quat_wxyz_to_matrix"]


def quat_wxyz_to_matrix(quat: npt.ArrayLike, *, normalize: bool = True) -> npt.NDArray[np.float64]:
    """Rotation matrix (3, 3) of a w x y z quaternion (4,), or matrices (..., 3, 3) of quaternions (..., 4).

    Args:
        quat: the quaternion(s), w first.
        normalize: divide by the norm first (a unit quaternion with ``normalize=False`` gives the same
            matrix up to rounding; a non-unit one then gives a scaled, non-orthogonal matrix).
    """
    q = np.asarray(quat, dtype=np.float64)
    if q.shape[-1:] != (4,):
        raise ValueError(f"a quaternion has 4 components (w, x, y, z), got shape {q.shape}")
    if q.ndim == 1:
        # plain floats (the same IEEE arithmetic as numpy scalars, a tenth of the cost); the norm is
        # np.linalg.norm's own sqrt(q·q)
        w, x, y, z = (q / math.sqrt(q.dot(q)) if normalize else q).tolist()
        return np.array(
            [
                [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
            ]
        )
    if normalize:
        q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = np.moveaxis(q, -1, 0)
    R = np.empty((*q.shape[:-1], 3, 3))
    R[..., 0, 0] = 1 - 2 * (y * y + z * z)
    R[..., 0, 1] = 2 * (x * y - w * z)
    R[..., 0, 2] = 2 * (x * z + w * y)
    R[..., 1, 0] = 2 * (x * y + w * z)
    R[..., 1, 1] = 1 - 2 * (x * x + z * z)
    R[..., 1, 2] = 2 * (y * z - w * x)
    R[..., 2, 0] = 2 * (x * z - w * y)
    R[..., 2, 1] = 2 * (y * z + w * x)
    R[..., 2, 2] = 1 - 2 * (x * x + y * y)
    return R

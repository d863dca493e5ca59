"""The support-relative dynamic-CoM observation (docs/robot.md §6, paper appendix "Deployability").

Two computations of the same quantity, which must agree to numerical precision under the same model and
support mask (tests/controller/test_dyncom.py, ``ddc check com``):

- `DynamicCom.compute` — **on board**: joint encoders, the gyro and the IMU quaternion only.
  ``rᴮ = d_c − d_s`` and ``ṙᴮ = ωᴮ × (d_c − d_s) + (J_c − J_s) q̇``; the base linear velocity never
  appears (it cancels in the relative formulation).
- `scorer.simcom.dyncom_from_sim` — **in the simulator** (simulator-side code, not here: the deployable
  controller never imports it): MuJoCo's per-body world positions and world velocities of the body
  origins (true base velocity included), ``rᵂ = c̃ − s``, ``ṙᵂ = dc̃/dt − ds/dt``, rotated into the base
  frame with the true base rotation.

Conventions every consumer must follow:

- **CoM proxy** ``c̃``: the mass-weighted URDF link *origins* over all links of
  `kinematics.link_frames` with `kinematics.link_masses` (not the link CoMs: the deployable proxy).
  Metrics use the true CoM (`scorer.simcom.true_com`), never the proxy.
- **Foot point**: the sole centre, `feet.SOLE_CENTER_FOOT` in each ``*_ankle_roll_link`` frame (the
  centre of the foot's support polygon on the floor). The support centre is
  ``d_s = w_L d_sole,L + w_R d_sole,R`` with ``w_L + w_R = 1``.
- **Base frame B**: the pelvis frame (= the IMU frame, the URDF ``imu_in_pelvis`` joint has no rotation).
  ``ṙᴮ`` is the *world-frame* relative velocity expressed in base coordinates,
  ``Rᵀ(dc̃/dt − ds/dt)``, not the coordinate derivative of ``rᴮ``.
- **Heading frame H**: z up (against gravity), x = the base x axis projected onto the horizontal plane
  and normalised, y = z × x. A vector goes B → H by ``R_tilt = R_yaw(ψ)ᵀ R``, which depends on roll and
  pitch only — so H needs the IMU's gravity direction but never its (drifting) yaw. ``r_h`` and
  ``rdot_h`` are the 3-d vectors in H; their xy part is the horizontal pair of the observation
  ``obs = [r_h.x, r_h.y, rdot_h.x, rdot_h.y]``. (When the base x axis is vertical — a fallen robot —
  the heading is undefined and H falls back to ψ = 0, i.e. ``R_tilt = R``.)
- **Support rule**: each sole centre's gravity-aligned height relative to the base is ``(R d_sole)·ẑ``;
  the lower foot supports; if the two are within `DOUBLE_SUPPORT_BAND` (3 cm), double support with
  fixed weights 0.5/0.5. A caller that knows the contact mask passes ``support_weights`` instead.

Everything here is plain arrays and pinocchio: no Zenoh, no MuJoCo.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Sequence
from typing import Literal

import numpy as np
import numpy.typing as npt
import pinocchio as pin

from ddc.robot import kinematics

Array = npt.NDArray[np.float64]
SupportMode = Literal["left", "right", "double"]
VecLike = Sequence[float] | npt.NDArray[np.floating]
"""A short float vector: a numpy array or a sequence of floats."""

DOUBLE_SUPPORT_BAND = 0.03
"""Feet whose sole centres are within this gravity-aligned height difference (m) are both in support."""

_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
_LEFT = np.array([1.0, 0.0])
_RIGHT = np.array([0.0, 1.0])
_DOUBLE = np.array([0.5, 0.5])
for _w in (_LEFT, _RIGHT, _DOUBLE):
    _w.flags.writeable = False


@dataclasses.dataclass(frozen=True, slots=True)
class DynComResult:
    """The support-relative dynamic-CoM state of one instant (all arrays float64)."""

    r_b: Array
    """(3,) proxy CoM relative to the support centre, base frame: ``d_c − d_s`` (m)."""
    rdot_b: Array
    """(3,) world-frame relative velocity in base coordinates: ``ωᴮ × (d_c − d_s) + (J_c − J_s) q̇`` (m/s)."""
    r_h: Array
    """(3,) ``r_b`` in the heading frame H (``R_tilt r_b``); its xy is the horizontal offset."""
    rdot_h: Array
    """(3,) ``rdot_b`` in the heading frame H; its xy is the horizontal relative velocity."""
    obs: Array
    """(4,) the actor's ``o_bal``: ``[r_h[:2], rdot_h[:2]]``."""
    support_weights: Array
    """(2,) weights (left, right) of the two sole centres in the support centre; they sum to 1."""
    support_mode: SupportMode
    """``'left'``, ``'right'`` or ``'double'``."""
    proxy_com_b: Array
    """(3,) the CoM proxy ``d_c`` in the base frame, relative to the base origin (m)."""
    foot_height: Array
    """(2,) gravity-aligned heights (left, right) of the sole centres relative to the base origin (m);
    negative when the feet are below the pelvis."""


def support_from_heights(foot_height: VecLike) -> tuple[Array, SupportMode]:
    """The deployable support rule: the lower sole supports; within `DOUBLE_SUPPORT_BAND`, both do.

    Args:
        foot_height: gravity-aligned heights (left, right) of the two sole centres (m), any common origin.

    Returns:
        The support weights (left, right) and the support mode.
    """
    h_left, h_right = float(foot_height[0]), float(foot_height[1])
    if abs(h_left - h_right) <= DOUBLE_SUPPORT_BAND:
        return _DOUBLE, "double"
    return (_LEFT, "left") if h_left < h_right else (_RIGHT, "right")


def support_override(weights: VecLike) -> tuple[Array, SupportMode]:
    """Support weights given by a caller that knows the contact mask, checked, and their mode."""
    w = np.array(weights, dtype=np.float64)  # a copy: the result must not alias the caller's array
    if w.shape != (2,) or w[0] < 0.0 or w[1] < 0.0 or abs(w[0] + w[1] - 1.0) > 1e-9:
        raise ValueError(f"support_weights must be 2 non-negative weights summing to 1, got {weights!r}")
    if w[1] == 0.0:
        return w, "left"
    if w[0] == 0.0:
        return w, "right"
    return w, "double"


def heading_tilt(R: Array) -> Array:
    """``R_tilt = R_yaw(ψ)ᵀ R``: base → heading frame, from the base → world rotation ``R``.

    ψ is the heading of the base x axis projected onto the horizontal plane, so the result depends only
    on the base's roll and pitch (the IMU's gravity direction). If that projection vanishes (base x axis
    vertical) the heading is undefined and ψ = 0 is used.
    """
    cx, sx = float(R[0, 0]), float(R[1, 0])
    n = math.hypot(cx, sx)
    if n < 1e-12:
        return np.array(R, dtype=np.float64)
    cx, sx = cx / n, sx / n
    return np.array(((cx, sx, 0.0), (-sx, cx, 0.0), (0.0, 0.0, 1.0))) @ R


def cross_rows(a: Array, b: Array) -> Array:
    """Row-wise cross product of (n, 3) arrays (np.cross has ~15 µs of fixed overhead)."""
    out = np.empty_like(b)
    out[:, 0] = a[:, 1] * b[:, 2] - a[:, 2] * b[:, 1]
    out[:, 1] = a[:, 2] * b[:, 0] - a[:, 0] * b[:, 2]
    out[:, 2] = a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]
    return out


def _proxy_model() -> tuple[pin.Model, tuple[int, int]]:
    """A copy of the G1 pinocchio model whose inertias are point masses at the link origins, plus the
    ids of the two sole-centre frames added to it.

    Each joint carries the links rigidly attached to it (BODY frames with that ``parentJoint``, at their
    ``placement``); replacing the joint's inertia by point masses at those link origins makes pinocchio's
    centre of mass exactly the mass-weighted link-origin proxy, with its velocity and Jacobian for free.
    """
    model = pin.Model(kinematics.pin_model())
    per_joint = [pin.Inertia.Zero() for _ in range(model.njoints)]
    for name, mass in zip(kinematics.link_frames(), kinematics.link_masses()):
        frame = model.frames[model.getFrameId(name, pin.FrameType.BODY)]
        if mass > 0.0:
            point = pin.Inertia(float(mass), frame.placement.translation.copy(), np.zeros((3, 3)))
            per_joint[frame.parentJoint] = per_joint[frame.parentJoint] + point
    for j, inertia in enumerate(per_joint):
        model.inertias[j] = inertia
    return model, kinematics.add_sole_frames(model)


@functools.cache
def proxy_model() -> tuple[pin.Model, tuple[int, int]]:
    """The cached point-mass proxy model and its sole-frame ids (see `_proxy_model`). Do not mutate."""
    return _proxy_model()


class DynamicCom:
    """On-board reconstruction of the support-relative dynamic CoM from encoders and the IMU.

    Holds its own pinocchio data (one instance per thread). The base is placed at the origin with
    identity orientation and twist ``[0, 0, 0, ωᴮ, q̇]``: pinocchio's "world" is then the base frame, and
    the velocity it reports for any point is ``ωᴮ × d + J q̇`` — exactly the deployable terms, with the
    base linear velocity absent by construction.
    """

    def __init__(self) -> None:
        self._model, (self._left, self._right) = proxy_model()
        self._data = self._model.createData()
        self._q = pin.neutral(self._model)  # base at the origin, identity quaternion
        self._v = np.zeros(self._model.nv)

    def compute(
        self,
        q: npt.ArrayLike,
        dq: npt.ArrayLike,
        gyro: npt.ArrayLike,
        imu_quat: VecLike,
        support_weights: VecLike | None = None,
    ) -> DynComResult:
        """The dynamic-CoM state from one LowState.

        Args:
            q: (29,) joint positions (rad), joint order of `g1.JOINT_NAMES`.
            dq: (29,) joint velocities (rad/s).
            gyro: (3,) base angular velocity in the pelvis/IMU frame (rad/s).
            imu_quat: (4,) base orientation quaternion w, x, y, z (base → world); normalised here.
            support_weights: (left, right) weights to use instead of the gravity-aligned support rule
                (when the caller knows the contact mask).

        Returns:
            The `DynComResult`.
        """
        self._q[7:] = q
        self._v[3:6] = gyro
        self._v[6:] = dq
        model, data = self._model, self._data
        d_c = pin.centerOfMass(model, data, self._q, self._v, False).copy()
        v_c = data.vcom[0].copy()
        d_l = pin.updateFramePlacement(model, data, self._left).translation.copy()
        d_r = pin.updateFramePlacement(model, data, self._right).translation.copy()

        w, x, y, z = (float(c) for c in imu_quat)
        R = pin.Quaternion(w, x, y, z).normalized().toRotationMatrix()
        R_tilt = heading_tilt(R)
        foot_height = np.array((d_l, d_r)) @ R[2]
        if support_weights is None:
            weights, mode = support_from_heights(foot_height)
        else:
            weights, mode = support_override(support_weights)

        if mode == "left":
            d_s = d_l
            v_s = pin.getFrameVelocity(model, data, self._left, _LWA).linear
        elif mode == "right":
            d_s = d_r
            v_s = pin.getFrameVelocity(model, data, self._right, _LWA).linear
        else:
            w_l, w_r = float(weights[0]), float(weights[1])
            d_s = w_l * d_l + w_r * d_r
            v_s = (w_l * pin.getFrameVelocity(model, data, self._left, _LWA).linear
                   + w_r * pin.getFrameVelocity(model, data, self._right, _LWA).linear)
        r_b = d_c - d_s
        rdot_b = v_c - v_s
        return dyncom_result(r_b, rdot_b, R_tilt, weights, mode, d_c, foot_height)

    def jacobians(self, q: npt.ArrayLike) -> tuple[Array, Array]:
        """Base-frame Jacobians w.r.t. the 29 joint velocities.

        Args:
            q: (29,) joint positions (rad).

        Returns:
            ``J_c`` (3, 29) of the CoM proxy ``d_c`` and ``J_sole`` (2, 3, 29) of the (left, right) sole
            centres, so that ``ṙᴮ = ωᴮ × rᴮ + (J_c − Σ wᵢ J_sole,i) q̇``.
        """
        self._q[7:] = q
        model, data = self._model, self._data
        J_c = pin.jacobianCenterOfMass(model, data, self._q, False)[:, 6:].copy()
        J_s = np.stack([
            pin.computeFrameJacobian(model, data, self._q, fid, _LWA)[:3, 6:].copy()
            for fid in (self._left, self._right)
        ])
        return J_c, J_s


def dyncom_result(
    r_b: Array,
    rdot_b: Array,
    R_tilt: Array,
    weights: Array,
    mode: SupportMode,
    proxy_com_b: Array,
    foot_height: Array,
) -> DynComResult:
    r_h = R_tilt @ r_b
    rdot_h = R_tilt @ rdot_b
    obs = np.array([r_h[0], r_h[1], rdot_h[0], rdot_h[1]])
    return DynComResult(r_b=r_b, rdot_b=rdot_b, r_h=r_h, rdot_h=rdot_h, obs=obs,
                        support_weights=weights, support_mode=mode, proxy_com_b=proxy_com_b,
                        foot_height=foot_height)

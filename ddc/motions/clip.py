"""The clip format (v1) and the one loader every role uses.

A clip file is an ``.npz`` (uncompressed; written deterministically: fixed zip timestamps and member
order, so the same clip gives the same bytes) with:

=================  ===========  ===============================================================
key                shape        meaning
=================  ===========  ===============================================================
format_version     ()           `FORMAT_VERSION`
root_pos           (T, 3)       pelvis position, world, m
root_quat          (T, 4)       pelvis orientation, world, **w x y z** (MuJoCo order)
joint_pos          (T, 29)      joint positions, rad, Unitree motor order (`g1.JOINT_NAMES`)
support            (T, 2)       1 where the (left, right) foot is a support foot (flat, fixed)
fps                ()           frame rate, Hz (50)
ss_window          (2,)         [start, end) frames of the single-support window
meta_json          ()           JSON: clip_id, side, class, pelvis_height, swing_height, generator
                                version, seed, config hash, source
=================  ===========  ===============================================================

Derived quantities — joint velocities (central differences), root linear / angular velocity, the
12 keypoints and 14 critic bodies by forward kinematics, the true CoM — are computed by `Clip.derived`
(pinocchio on the same URDF), never stored, so every role derives them the same way.
"""

from __future__ import annotations

import functools
import io
import json
import pathlib
import zipfile
from dataclasses import dataclass, field
from typing import Any, Literal, overload

import numpy as np
import numpy.typing as npt

from ddc.motions.reference import Reference
from ddc.robot import g1

Array = npt.NDArray[np.float64]
FORMAT_VERSION = 1
FPS = float(g1.CONTROL_HZ)
"""Frames per second of a clip (the control rate)."""


class MotionError(ValueError):
    """A clip cannot be used; the message names the file and the field."""


@dataclass(frozen=True)
class Derived:
    """Quantities every role derives from a clip the same way."""

    joint_vel: Array
    """(T, 29) rad/s."""
    root_lin_vel: Array
    """(T, 3) world, m/s."""
    root_ang_vel: Array
    """(T, 3) body frame, rad/s (MuJoCo free-joint convention; what the pelvis gyro reads)."""
    root_ang_vel_world: Array
    """(T, 3) the same angular velocity in the world frame, rad/s."""
    keypoint_pos: Array
    """(T, 12, 3) world positions of `g1.KEYPOINT_BODIES`."""
    keypoint_quat: Array
    """(T, 12, 4) world orientations (w x y z) of `g1.KEYPOINT_BODIES`."""
    body_pos: Array
    """(T, 14, 3) world positions of `g1.CRITIC_BODIES`."""
    body_quat: Array
    """(T, 14, 4) world orientations (w x y z) of `g1.CRITIC_BODIES`."""
    com_pos: Array
    """(T, 3) true whole-body CoM."""


@dataclass(frozen=True)
class FrameReference:
    """What a controller needs from the reference at one frame."""

    joint_pos: Array
    """(29,) reference joint positions, rad, Unitree order."""
    joint_vel: Array
    """(29,) reference joint velocities, rad/s."""
    root_quat: Array
    """(4,) reference root (pelvis) orientation, w x y z, world."""
    support: Array
    """(2,) reference support phase (left, right): 1.0 where that foot supports."""
    root_pos: Array
    """(3,) reference root position, m, world."""


@dataclass(frozen=True, eq=False)
class Clip:
    """One motion clip (see the module docstring for fields and conventions)."""

    root_pos: Array
    root_quat: Array
    joint_pos: Array
    support: npt.NDArray[Any]
    ss_window: tuple[int, int]
    fps: float = FPS
    meta: dict[str, Any] = field(default_factory=dict)
    source: str = ""
    """Where the clip was loaded from (for error messages)."""

    def __post_init__(self) -> None:
        validate(self)

    @property
    def clip_id(self) -> str:
        return str(self.meta.get("clip_id", pathlib.Path(self.source).stem))

    @property
    def side(self) -> Literal["left", "right"]:
        side = self.meta.get("side", "left")
        return "right" if side == "right" else "left"

    @property
    def clip_class(self) -> str:
        return str(self.meta.get("class", ""))

    @property
    def num_frames(self) -> int:
        return int(self.joint_pos.shape[0])

    def qpos(self, frame: int) -> Array:
        """MuJoCo qpos (pos, quat wxyz, 29 joints) of a frame."""
        return np.concatenate([self.root_pos[frame], self.root_quat[frame], self.joint_pos[frame]])

    def qvel(self, frame: int) -> Array:
        """MuJoCo qvel (world linear, body angular, 29 joint velocities) of a frame."""
        d = self.derived
        return np.concatenate([d.root_lin_vel[frame], d.root_ang_vel[frame], d.joint_vel[frame]])

    @functools.cached_property
    def derived(self) -> Derived:
        return derive(self)

    @overload
    def reference(self, frame: None = None) -> Reference: ...

    @overload
    def reference(self, frame: int) -> FrameReference: ...

    def reference(self, frame: int | None = None) -> Reference | FrameReference:
        """With no frame, the `Reference` of the whole clip (what a controller tracks); with
        ``frame``, the `FrameReference` of that frame (clamped to the clip: the motion holds its first /
        last frame beyond the ends, as a look-ahead needs)."""
        if frame is not None:
            k = min(max(int(frame), 0), self.num_frames - 1)
            return FrameReference(joint_pos=self.joint_pos[k].copy(), joint_vel=self.derived.joint_vel[k].copy(),
                                  root_quat=self.root_quat[k].copy(), support=self.support[k].astype(np.float64),
                                  root_pos=self.root_pos[k].copy())
        return Reference(joint_pos=self.joint_pos.copy(), joint_vel=self.derived.joint_vel.copy(),
                         root_quat=self.root_quat.copy(), root_pos=self.root_pos.copy(),
                         support=self.support.astype(np.float64), clip_id=self.clip_id, ss_window=self.ss_window)

    def save(self, path: str | pathlib.Path) -> None:
        """Write the clip deterministically (same clip → same bytes)."""
        arrays: dict[str, np.ndarray] = {
            "format_version": np.array(FORMAT_VERSION, np.int64),
            "root_pos": np.asarray(self.root_pos, np.float64),
            "root_quat": np.asarray(self.root_quat, np.float64),
            "joint_pos": np.asarray(self.joint_pos, np.float64),
            "support": np.asarray(self.support, np.uint8),
            "fps": np.array(self.fps, np.float64),
            "ss_window": np.array(self.ss_window, np.int64),
            "meta_json": np.array(json.dumps(self.meta, sort_keys=True)),
        }
        write_npz(path, arrays)


def write_npz(path: str | pathlib.Path, arrays: dict[str, np.ndarray]) -> None:
    """An uncompressed ``.npz`` with fixed timestamps and member order: reproducible bytes."""
    path = pathlib.Path(path)
    tmp = path.with_suffix(path.suffix + ".tmp")
    with zipfile.ZipFile(tmp, "w", compression=zipfile.ZIP_STORED) as zf:
        for name in sorted(arrays):
            buf = io.BytesIO()
            arr = np.asarray(arrays[name])
            np.lib.format.write_array(buf, arr if arr.flags.c_contiguous else arr.copy(order="C"), allow_pickle=False)
            info = zipfile.ZipInfo(f"{name}.npy", date_time=(1980, 1, 1, 0, 0, 0))
            info.external_attr = 0o644 << 16
            zf.writestr(info, buf.getvalue())
    tmp.replace(path)


def _field(data: Any, name: str, where: str) -> np.ndarray:
    if name not in data:
        raise MotionError(f"{where}: missing field {name!r}")
    return np.asarray(data[name])


def load_clip(path: str | pathlib.Path) -> Clip:
    """Load a clip file; `MotionError` names the file and the field for anything wrong."""
    path = pathlib.Path(path)
    if not path.is_file():
        raise MotionError(f"{path}: no such clip file")
    try:
        data = np.load(path, allow_pickle=False)
    except (OSError, ValueError, zipfile.BadZipFile) as exc:
        raise MotionError(f"{path}: not a clip file ({exc})") from exc
    with data:
        where = str(path)
        version = int(_field(data, "format_version", where))
        if version != FORMAT_VERSION:
            raise MotionError(f"{where}: format_version {version}, this loader reads {FORMAT_VERSION}")
        try:
            meta = json.loads(str(_field(data, "meta_json", where)))
        except json.JSONDecodeError as exc:
            raise MotionError(f"{where}: meta_json is not JSON ({exc})") from exc
        window = _field(data, "ss_window", where).astype(int)
        return Clip(
            root_pos=_field(data, "root_pos", where).astype(np.float64),
            root_quat=_field(data, "root_quat", where).astype(np.float64),
            joint_pos=_field(data, "joint_pos", where).astype(np.float64),
            support=_field(data, "support", where).astype(np.uint8),
            ss_window=(int(window[0]), int(window[1])),
            fps=float(_field(data, "fps", where)),
            meta=meta,
            source=where,
        )


def validate(clip: Clip) -> None:
    """Structural checks of a clip: shapes, DoF count, fps, finite values, unit quaternions, window."""
    where = clip.source or "clip"
    t = clip.joint_pos.shape[0] if clip.joint_pos.ndim == 2 else -1
    if clip.joint_pos.ndim != 2 or clip.joint_pos.shape[1] != g1.NUM_DOF:
        raise MotionError(f"{where}: joint_pos has shape {clip.joint_pos.shape}, expected (T, {g1.NUM_DOF}) "
                          f"joints in Unitree order")
    for name, shape in (("root_pos", (t, 3)), ("root_quat", (t, 4)), ("support", (t, 2))):
        arr = getattr(clip, name)
        if arr.shape != shape:
            raise MotionError(f"{where}: {name} has shape {arr.shape}, expected {shape}")
    for name in ("root_pos", "root_quat", "joint_pos"):
        if not np.all(np.isfinite(getattr(clip, name))):
            raise MotionError(f"{where}: {name} contains NaN or Inf")
    if abs(clip.fps - FPS) > 1e-9:
        raise MotionError(f"{where}: fps is {clip.fps}, clips are {FPS:g} Hz (resample AMS clips with load_ams)")
    norms = np.linalg.norm(clip.root_quat, axis=1)
    if np.any(np.abs(norms - 1.0) > 1e-6):
        raise MotionError(f"{where}: root_quat is not unit-norm (|q| in [{norms.min():.4f}, {norms.max():.4f}])")
    start, end = clip.ss_window
    if not 0 <= start < end <= t:
        raise MotionError(f"{where}: ss_window {clip.ss_window} outside [0, {t}]")
    if t < 3:
        raise MotionError(f"{where}: {t} frames; a clip needs at least 3")


@functools.cache
def _fk_frames() -> tuple[Any, list[int], list[int], list[int]]:
    import pinocchio as pin

    from ddc.robot.kinematics import pin_model

    model = pin_model()
    kp = [model.getFrameId(n, pin.FrameType.BODY) for n in g1.KEYPOINT_BODIES]
    cb = [model.getFrameId(n, pin.FrameType.BODY) for n in g1.CRITIC_BODIES]
    return model, kp, cb, []


def _quat_xyzw_to_wxyz(q: Array) -> Array:
    return np.concatenate([q[..., 3:4], q[..., :3]], axis=-1)


def derive(clip: Clip) -> Derived:
    """Joint and root velocities by central differences, bodies and CoM by forward kinematics."""
    import pinocchio as pin

    from ddc.robot.kinematics import mj_to_pin_q
    from ddc.robot.rotations import quat_wxyz_to_matrix

    model, kp_ids, cb_ids, _ = _fk_frames()
    data = model.createData()
    dt = 1.0 / clip.fps
    jv = np.gradient(clip.joint_pos, dt, axis=0)
    lin = np.gradient(clip.root_pos, dt, axis=0)
    T = clip.num_frames
    ang = np.zeros((T, 3))
    rots = np.stack([quat_wxyz_to_matrix(q, normalize=False) for q in clip.root_quat])
    for k in range(T):
        a, b = max(k - 1, 0), min(k + 1, T - 1)
        dR = rots[a].T @ rots[b]  # body-frame rotation from frame a to b
        ang[k] = pin.log3(dR) / ((b - a) * dt)
    kp = np.zeros((T, len(kp_ids), 3))
    kq = np.zeros((T, len(kp_ids), 4))
    bp = np.zeros((T, len(cb_ids), 3))
    bq = np.zeros((T, len(cb_ids), 4))
    com = np.zeros((T, 3))
    for k in range(T):
        q = mj_to_pin_q(clip.qpos(k))
        pin.framesForwardKinematics(model, data, q)
        for i, f in enumerate(kp_ids):
            kp[k, i] = data.oMf[f].translation
            kq[k, i] = _quat_xyzw_to_wxyz(pin.Quaternion(data.oMf[f].rotation).coeffs())
        for i, f in enumerate(cb_ids):
            bp[k, i] = data.oMf[f].translation
            bq[k, i] = _quat_xyzw_to_wxyz(pin.Quaternion(data.oMf[f].rotation).coeffs())
        com[k] = pin.centerOfMass(model, data, q)
    ang_world = np.einsum("tij,tj->ti", rots, ang)
    return Derived(joint_vel=jv, root_lin_vel=lin, root_ang_vel=ang, root_ang_vel_world=ang_world, keypoint_pos=kp,
                   keypoint_quat=kq, body_pos=bp, body_quat=bq, com_pos=com)


def derive_keypoints(clip: Clip) -> tuple[Array, Array]:
    """What an episode needs of `Clip.derived`, bit for bit, without the rest of it: the (T, 12, 3)
    keypoint positions and the (35,) MuJoCo qvel of the first frame.

    `derive` also converts 26 body rotations per frame to quaternions and computes the CoM (≈ 60 % of its
    time, which a scorer never reads); here each frame is one `pin.framesForwardKinematics` — the call
    `derive` makes, so the same placements — and the first frame's velocities are the same one-sided
    differences (`np.gradient`'s edge formula, ``pin.log3`` of the same rotation product). A clip whose
    `Clip.derived` exists already gives its own values.
    """
    if "derived" in vars(clip):
        return np.asarray(clip.derived.keypoint_pos), clip.qvel(0)
    import pinocchio as pin

    from ddc.robot.kinematics import mj_to_pin_q
    from ddc.robot.rotations import quat_wxyz_to_matrix

    model, kp_ids, _, _ = _fk_frames()
    data = model.createData()
    dt = 1.0 / clip.fps
    T = clip.num_frames
    kp = np.zeros((T, len(kp_ids), 3))
    for k in range(T):
        pin.framesForwardKinematics(model, data, mj_to_pin_q(clip.qpos(k)))
        for i, f in enumerate(kp_ids):
            kp[k, i] = data.oMf[f].translation
    # frame 0 of derive's central differences: np.gradient's first-order edge, (f[1] − f[0]) / dt
    jv = np.gradient(clip.joint_pos[:3], dt, axis=0)[0]
    lin = np.gradient(clip.root_pos[:3], dt, axis=0)[0]
    rots = np.stack([quat_wxyz_to_matrix(q, normalize=False) for q in clip.root_quat[:2]])
    ang = pin.log3(rots[0].T @ rots[1]) / dt  # derive's (b − a) dt with b − a = 1
    return kp, np.concatenate([lin, ang, jv])


def clip_from_pinocchio(
    q: Array, *, support: npt.NDArray[Any], ss_window: tuple[int, int], meta: dict[str, Any]
) -> Clip:
    """A clip from pinocchio configurations ``q`` [T, 36] (base xyz, quat xyzw, 29 joints)."""
    return Clip(root_pos=q[:, :3].copy(), root_quat=_quat_xyzw_to_wxyz(q[:, 3:7]), joint_pos=q[:, 7:].copy(),
                support=support.astype(np.uint8), ss_window=ss_window, meta=meta)

"""Loading AMS-format clips (the paper's source dataset) into the project's clip format.

An AMS pickle holds, per clip: ``root_trans_offset`` [T, 3] (m), ``root_rot`` [T, 4] (**x y z w**),
``dof`` [T, 29] (Unitree order), ``fps`` and ``stance_leg`` (``"left"``/``"right"`` or 0/1). A file is
either one clip's dict or a dict of name → clip dict. Clips are resampled to 50 Hz (linear for
positions and joints, slerp for the root orientation); the support flags come from the feet's heights
by forward kinematics (a foot within ``contact_height`` of the floor and flat supports); the
single-support window is the longest run with only the stance foot down.

Pickle is read only from users' own files: nothing on the wire is ever pickled.
"""

from __future__ import annotations

import pathlib
import pickle
from typing import Any

import numpy as np
import numpy.typing as npt

from ddc.motions.clip import FPS, Clip, MotionError
from ddc.robot import g1

Array = npt.NDArray[np.float64]


def _slerp(q0: Array, q1: Array, t: float) -> Array:
    dot = float(np.dot(q0, q1))
    if dot < 0.0:
        q1, dot = -q1, -dot
    if dot > 0.9995:
        out = q0 + t * (q1 - q0)
        return out / np.linalg.norm(out)
    theta = np.arccos(dot)
    return (np.sin((1 - t) * theta) * q0 + np.sin(t * theta) * q1) / np.sin(theta)


def resample(values: Array, fps_in: float, fps_out: float = FPS, *, quaternion: bool = False) -> Array:
    """Resample [T, D] samples from ``fps_in`` to ``fps_out`` over the same duration."""
    n_in = values.shape[0]
    duration = (n_in - 1) / fps_in
    n_out = int(np.floor(duration * fps_out + 1e-9)) + 1
    t_out = np.arange(n_out) / fps_out
    x = t_out * fps_in
    i0 = np.clip(np.floor(x).astype(int), 0, n_in - 1)
    i1 = np.clip(i0 + 1, 0, n_in - 1)
    w = x - i0
    if not quaternion:
        return values[i0] * (1 - w)[:, None] + values[i1] * w[:, None]
    return np.stack([_slerp(values[a], values[b], float(t)) for a, b, t in zip(i0, i1, w)])


def _support_from_fk(root_pos: Array, root_quat: Array, joints: Array, contact_height: float) -> npt.NDArray[Any]:
    import pinocchio as pin

    from ddc.robot import feet
    from ddc.robot.kinematics import mj_to_pin_q, pin_model

    model = pin_model()
    data = model.createData()
    ids = [model.getFrameId(n, pin.FrameType.BODY) for n in g1.FOOT_BODIES]
    flags = np.zeros((joints.shape[0], 2), np.uint8)
    for k in range(joints.shape[0]):
        q = mj_to_pin_q(np.concatenate([root_pos[k], root_quat[k], joints[k]]))
        pin.framesForwardKinematics(model, data, q)
        for i, f in enumerate(ids):
            verts = np.array([data.oMf[f].act(v) for v in feet.SUPPORT_POLYGON_FOOT])
            flags[k, i] = 1 if verts[:, 2].max() < contact_height else 0
    return flags


def _longest_single_run(flags: npt.NDArray[Any], stance: int) -> tuple[int, int]:
    single = (flags[:, stance] == 1) & (flags[:, 1 - stance] == 0)
    best, start = (0, 0), None
    for k, s in enumerate([*single.tolist(), False]):
        if s and start is None:
            start = k
        elif not s and start is not None:
            if k - start > best[1] - best[0]:
                best = (start, k)
            start = None
    if best[1] <= best[0]:
        raise MotionError("AMS clip has no single-support phase on its stance leg")
    return best


def _one(name: str, d: dict[str, Any], where: str, contact_height: float) -> Clip:
    for key in ("root_trans_offset", "root_rot", "dof", "fps"):
        if key not in d:
            raise MotionError(f"{where} [{name}]: missing field {key!r}")
    pos = np.asarray(d["root_trans_offset"], np.float64)
    rot_xyzw = np.asarray(d["root_rot"], np.float64)
    dof = np.asarray(d["dof"], np.float64)
    fps = float(d["fps"])
    if dof.ndim != 2 or dof.shape[1] != g1.NUM_DOF:
        raise MotionError(f"{where} [{name}]: dof has shape {dof.shape}, expected (T, {g1.NUM_DOF})")
    if not fps > 0:
        raise MotionError(f"{where} [{name}]: fps must be positive, got {fps}")
    if pos.shape != (dof.shape[0], 3) or rot_xyzw.shape != (dof.shape[0], 4):
        raise MotionError(f"{where} [{name}]: root_trans_offset {pos.shape} / root_rot {rot_xyzw.shape} do not "
                          f"match dof's {dof.shape[0]} frames")
    for key, arr in (("root_trans_offset", pos), ("root_rot", rot_xyzw), ("dof", dof)):
        if not np.all(np.isfinite(arr)):
            raise MotionError(f"{where} [{name}]: {key} contains NaN or Inf")
    rot = rot_xyzw[:, [3, 0, 1, 2]]
    rot /= np.linalg.norm(rot, axis=1, keepdims=True)
    pos50 = resample(pos, fps)
    rot50 = resample(rot, fps, quaternion=True)
    dof50 = resample(dof, fps)
    stance_raw = d.get("stance_leg", "left")
    stance = 1 if stance_raw in ("right", 1, "1") else 0
    flags = _support_from_fk(pos50, rot50, dof50, contact_height)
    window = _longest_single_run(flags, stance)
    meta = {"clip_id": name, "side": ("left", "right")[stance], "class": "", "source": "ams",
            "source_fps": fps}
    return Clip(root_pos=pos50, root_quat=rot50, joint_pos=dof50, support=flags, ss_window=window, meta=meta,
                source=f"{where} [{name}]")


def load_ams(path: str | pathlib.Path, *, contact_height: float = 0.02) -> list[Clip]:
    """Every clip of an AMS-format pickle, resampled to 50 Hz."""
    path = pathlib.Path(path)
    if not path.is_file():
        raise MotionError(f"{path}: no such AMS file")
    try:
        with path.open("rb") as fh:
            data = pickle.load(fh)
    except (pickle.UnpicklingError, EOFError, AttributeError, ImportError) as exc:
        raise MotionError(f"{path}: not an AMS pickle ({exc})") from exc
    if not isinstance(data, dict):
        raise MotionError(f"{path}: expected a dict (one clip, or name → clip)")
    if "dof" in data:
        return [_one(path.stem, data, str(path), contact_height)]
    return [_one(str(name), clip, str(path), contact_height) for name, clip in data.items()]

"""``ddc check <name>``: numerical self-checks of the pure cores.

``ddc check com`` (the paper's appendix "Deployability" and its proxy-error table):

1. **Equivalence** — on random states (joints within limits, random base orientation, random base
   linear and angular velocity, a fixed support mask), the on-board reconstruction
   (`DynamicCom.compute`, encoders + gyro + IMU quaternion) equals the simulator value
   (`dyncom_from_sim`, MuJoCo's per-body world velocities with the true base velocity). Exit code 1 if
   the largest absolute difference exceeds the tolerance.
2. **Proxy error** — the deployable CoM proxy (mass-weighted link origins) against the true whole-body
   CoM, over standing, crouching and single-leg poses with the support foot flat on the floor and small
   joint velocities (the support foot held still): 3-D position error, horizontal xCoM error (capture
   point ``ξ = c + ċ/ω₀``, ``ω₀ = √(g/h)`` with ``h`` the true CoM height for both), and the signed
   fore–aft (AP, heading x) and mediolateral (ML, heading y) bias of ``c̃ − c``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Literal

import numpy as np
import numpy.typing as npt

from ddc import verbs

if TYPE_CHECKING:
    import mujoco

Array = npt.NDArray[np.float64]
Stance = Literal["left", "right", "double"]


@dataclass(frozen=True, kw_only=True)
class ComCheckCfg:
    """What ``ddc check com`` runs."""

    samples: int = 2000
    """Random states for the on-board vs simulator comparison."""
    seed: int = 0
    """Seed of the random states and of the pose set."""
    tolerance: float = 1e-6
    """Largest admissible |on-board − simulator| difference (m, m/s); exit code 1 above it."""
    single_leg_poses: int = 400
    """Single-leg poses (half per stance foot) in the proxy-vs-true-CoM table."""
    crouches: int = 12
    """Crouch depths (hip/knee/ankle pitch of the default stand scaled) in the table."""
    velocity_draws: int = 4
    """Random joint-velocity draws per pose (frames per pose) for the xCoM error."""
    joint_velocity_std: float = 0.3
    """Standard deviation of those joint velocities (rad/s); the base twist keeps the support foot still."""

    def __post_init__(self) -> None:
        if self.samples < 1 or self.single_leg_poses < 0 or self.crouches < 0 or self.velocity_draws < 1:
            raise ValueError("ComCheckCfg: samples and velocity_draws must be ≥ 1, pose counts ≥ 0")
        if self.tolerance <= 0 or self.joint_velocity_std < 0:
            raise ValueError("ComCheckCfg: tolerance must be positive, joint_velocity_std non-negative")


# ------------------------------------------------------------------------------------------ equivalence

_COMPARED = ("r_b", "rdot_b", "r_h", "rdot_h", "obs", "proxy_com_b", "foot_height")
_MASKS: dict[str, tuple[float, float]] = {"left": (1.0, 0.0), "right": (0.0, 1.0), "double": (0.5, 0.5)}


def equivalence_errors(samples: int, seed: int) -> dict[str, float]:
    """Largest |on-board − simulator| per result field over ``samples`` random states, the support mask
    cycling through left, right and double."""
    import mujoco

    from ddc.controller import dyncom
    from ddc.robot import g1, kinematics, plant
    from ddc.scorer import simcom

    model = plant.build_model()
    data = mujoco.MjData(model)
    index = simcom.SimComIndex.of(model)
    onboard = dyncom.DynamicCom()
    rng = np.random.default_rng(seed)
    worst = dict.fromkeys(_COMPARED, 0.0)
    masks = tuple(_MASKS.values())
    for i in range(samples):
        data.qpos[:] = kinematics.pin_to_mj_q(kinematics.random_configuration(rng))
        data.qvel[0:3] = rng.normal(scale=1.0, size=3)
        data.qvel[3:6] = rng.normal(scale=2.0, size=3)
        data.qvel[6:] = rng.normal(scale=2.0, size=g1.NUM_DOF)
        simcom.refresh_kinematics(model, data)
        mask = masks[i % len(masks)]
        a = onboard.compute(*simcom.onboard_inputs(data), support_weights=mask)
        b = simcom.dyncom_from_sim(model, data, mask, index=index)
        for name in _COMPARED:
            worst[name] = max(worst[name], float(np.abs(getattr(a, name) - getattr(b, name)).max()))
    return worst


# --------------------------------------------------------------------------------------------- pose set


@dataclass(frozen=True)
class BalancePose:
    """A pose standing on the floor: MuJoCo qpos/qvel and which foot (feet) carries it."""

    kind: Literal["stand", "crouch", "single-leg"]
    stance: Stance
    qpos: Array
    qvel: Array


def _set(joints: Array, values: dict[str, float]) -> None:
    from ddc.robot import g1

    for name, value in values.items():
        joints[g1.JOINT_INDEX[name + "_joint"]] = value


def crouch_joints(scale: float) -> Array:
    """The default stand with hip pitch, knee and ankle pitch of both legs scaled by ``scale``."""
    from ddc.robot import g1, kinematics

    joints = np.array(g1.DEFAULT_POSE)
    for side in ("left", "right"):
        for j in ("hip_pitch", "knee", "ankle_pitch"):
            joints[g1.JOINT_INDEX[f"{side}_{j}_joint"]] *= scale
    lo, hi = kinematics.joint_limits()
    return np.clip(joints, lo, hi)


def single_leg_joints(rng: np.random.Generator, stance: Literal["left", "right"]) -> Array:
    """A random single-leg pose: stance leg near the stand, the other leg lifted (hip pitch, knee, hip
    roll varied), waist and arms varied. Sampled for a left stance and mirrored for a right one."""
    from ddc.robot import g1, kinematics

    u = rng.uniform
    j = np.array(g1.DEFAULT_POSE)
    hip, knee, roll = u(-0.6, 0.1), u(0.0, 1.0), u(-0.15, 0.15)
    _set(j, {
        "left_hip_pitch": hip, "left_knee": knee, "left_ankle_pitch": -(hip + knee) + u(-0.15, 0.15),
        "left_hip_roll": roll, "left_ankle_roll": -roll + u(-0.05, 0.05), "left_hip_yaw": u(-0.2, 0.2),
        "right_hip_pitch": u(-1.5, 0.3), "right_knee": u(0.1, 2.0), "right_hip_roll": u(-0.5, 0.05),
        "right_hip_yaw": u(-0.3, 0.3), "right_ankle_pitch": u(-0.5, 0.3), "right_ankle_roll": u(-0.2, 0.2),
        "waist_yaw": u(-0.6, 0.6), "waist_roll": u(-0.3, 0.3), "waist_pitch": u(-0.3, 0.4),
    })
    for arm in (g1.LEFT_ARM, g1.RIGHT_ARM):
        # (shoulder pitch, roll, yaw, elbow, wrist roll, pitch, yaw) with the left arm's signs
        left_sense = np.array([u(-1.5, 1.0), u(-0.2, 1.5), u(-0.8, 0.8), u(-0.5, 1.8),
                               u(-0.8, 0.8), u(-0.8, 0.8), u(-0.8, 0.8)])
        j[list(arm)] = left_sense * g1.MIRROR_SIGN[list(arm)]
    if stance == "right":
        j = g1.mirror_joints(j)
    lo, hi = kinematics.joint_limits()
    return np.clip(j, lo, hi)


def place_on_foot(joints: Array, foot: Literal["left", "right"]) -> Array:
    """MuJoCo qpos with these joints and the base placed so that ``foot`` lies flat on the floor.

    Forward kinematics with an identity base gives the foot's rotation ``R_f`` and position ``p_f`` in
    the base frame; the base rotation ``R_fᵀ`` makes the foot level (foot axes = world axes), and the
    base position puts the foot's contact spheres exactly on the floor, foot centred at the origin.
    """
    import pinocchio as pin

    from ddc.robot import feet, g1, kinematics

    model = kinematics.pin_model()
    data = model.createData()
    q = pin.neutral(model)
    q[7:] = joints
    fid = model.getFrameId(g1.FOOT_BODIES[0 if foot == "left" else 1], pin.FrameType.BODY)
    pin.framesForwardKinematics(model, data, q)
    R_f, p_f = data.oMf[fid].rotation, data.oMf[fid].translation
    R_b = R_f.T
    q[0:3] = np.array([0.0, 0.0, feet.SOLE_HEIGHT]) - R_b @ p_f
    q[3:7] = pin.Quaternion(R_b).normalized().coeffs()
    return kinematics.pin_to_mj_q(q)


def stance_velocity(qpos: Array, foot: Literal["left", "right"], dq: Array) -> Array:
    """MuJoCo qvel with joint velocities ``dq`` and the base twist that keeps ``foot`` still."""
    import pinocchio as pin

    from ddc.robot import g1, kinematics

    model = kinematics.pin_model()
    data = model.createData()
    q = kinematics.mj_to_pin_q(qpos)
    fid = model.getFrameId(g1.FOOT_BODIES[0 if foot == "left" else 1], pin.FrameType.BODY)
    J = pin.computeFrameJacobian(model, data, q, fid, pin.ReferenceFrame.LOCAL)
    v = np.zeros(model.nv)
    v[6:] = dq
    v[:6] = -np.linalg.solve(J[:, :6], J[:, 6:] @ dq)
    return kinematics.pin_to_mj_v(q, v)


def _valid_single_leg(model: mujoco.MjModel, data: mujoco.MjData, stance: Literal["left", "right"]) -> bool:
    """The lifted foot clearly above the floor (sole centre ≥ 5 cm, spheres ≥ 2 cm) and no other body
    origin below 5 cm."""
    import mujoco

    from ddc.robot import feet, g1

    swing = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, g1.FOOT_BODIES[1 if stance == "left" else 0])
    R = data.xmat[swing].reshape(3, 3)
    spheres = data.xpos[swing] + feet.FOOT_SPHERES @ R.T
    sole = data.xpos[swing] + R @ feet.SOLE_CENTER_FOOT
    if sole[2] < 0.05 or spheres[:, 2].min() - feet.SPHERE_RADIUS < 0.02:
        return False
    stance_links = {f"{stance}_ankle_pitch_link", f"{stance}_ankle_roll_link"}
    return all(model.body(b).name in stance_links or data.xpos[b, 2] >= 0.05 for b in range(1, model.nbody))


def balance_poses(cfg: ComCheckCfg, rng: np.random.Generator) -> list[BalancePose]:
    """The stand, ``cfg.crouches`` crouches and ``cfg.single_leg_poses`` single-leg poses, each
    ``cfg.velocity_draws`` times with small joint velocities (support foot still)."""
    import mujoco

    from ddc.robot import g1, plant
    from ddc.scorer import simcom

    model = plant.build_model()
    data = mujoco.MjData(model)
    shapes: list[tuple[Literal["stand", "crouch", "single-leg"], Stance, Array]] = [
        ("stand", "double", place_on_foot(np.array(g1.DEFAULT_POSE), "left"))
    ]
    shapes += [("crouch", "double", place_on_foot(crouch_joints(s), "left"))
               for s in np.linspace(0.5, 2.0, cfg.crouches)]
    for i in range(cfg.single_leg_poses):
        stance: Literal["left", "right"] = "left" if i % 2 == 0 else "right"
        for _ in range(100):
            data.qpos[:] = place_on_foot(single_leg_joints(rng, stance), stance)
            simcom.refresh_kinematics(model, data)
            if _valid_single_leg(model, data, stance):
                shapes.append(("single-leg", stance, np.array(data.qpos)))
                break
        else:
            raise RuntimeError("could not sample a valid single-leg pose in 100 tries")

    poses = []
    for kind, stance_, qpos in shapes:
        foot: Literal["left", "right"] = "right" if stance_ == "right" else "left"
        for _ in range(cfg.velocity_draws):
            dq = rng.normal(scale=cfg.joint_velocity_std, size=g1.NUM_DOF)
            qvel = stance_velocity(qpos, foot, dq)
            poses.append(BalancePose(kind=kind, stance=stance_, qpos=qpos, qvel=qvel))
    return poses


# ---------------------------------------------------------------------------------------- proxy error


@dataclass(frozen=True)
class ProxyErrorStats:
    """The proxy-error table (all in mm) over a set of frames."""

    frames: int
    com_error: tuple[float, float, float]
    """3-D |c̃ − c|: mean, P95, max."""
    xcom_error: tuple[float, float, float]
    """Horizontal |ξ̃ − ξ| (CoM height held to the true value): mean, P95, max."""
    ap_bias: float
    """Mean signed fore–aft (heading x) offset of c̃ − c."""
    ml_bias: float
    """Mean signed mediolateral (heading y) offset of c̃ − c."""
    ml_abs: tuple[float, float]
    """|ML| mean and P95."""


def _mean_p95_max(x: Array) -> tuple[float, float, float]:
    return float(x.mean()), float(np.percentile(x, 95)), float(x.max())


@dataclass(frozen=True)
class ProxyFrames:
    """Per-frame proxy-vs-true-CoM offsets (m) and the support the on-board rule picked."""

    com_error: Array
    """|c̃ − c| per frame."""
    xcom_error: Array
    """|ξ̃ − ξ| per frame, horizontal."""
    heading_offset: Array
    """(n, 2) c̃ − c in the heading frame: fore–aft (x), mediolateral (y)."""
    picked: tuple[Stance, ...]
    """The on-board support rule's choice per frame."""

    def stats(self, select: npt.NDArray[np.bool_] | None = None) -> ProxyErrorStats:
        """The table over the selected frames (all if None), in mm."""
        sel = np.ones(len(self.com_error), dtype=bool) if select is None else select
        mm = 1000.0
        ml = self.heading_offset[sel, 1] * mm
        return ProxyErrorStats(
            frames=int(sel.sum()),
            com_error=_mean_p95_max(self.com_error[sel] * mm),
            xcom_error=_mean_p95_max(self.xcom_error[sel] * mm),
            ap_bias=float(self.heading_offset[sel, 0].mean() * mm),
            ml_bias=float(ml.mean()),
            ml_abs=(float(np.abs(ml).mean()), float(np.percentile(np.abs(ml), 95))),
        )


def proxy_frames(poses: Sequence[BalancePose]) -> ProxyFrames:
    """The proxy-vs-true-CoM offsets over ``poses``, and the support the on-board rule picks in each."""
    import mujoco

    from ddc.controller import dyncom
    from ddc.robot import g1, plant
    from ddc.scorer import simcom

    model = plant.build_model()
    data = mujoco.MjData(model)
    index = simcom.SimComIndex.of(model)
    onboard = dyncom.DynamicCom()
    com_err, xcom_err, offsets, picked = [], [], [], []
    for pose in poses:
        data.qpos[:] = pose.qpos
        data.qvel[:] = pose.qvel
        simcom.refresh_kinematics(model, data)
        c, cdot = simcom.true_com(model, data)
        p, pdot = simcom.proxy_com(model, data, index)
        R = data.xmat[index.root_body].reshape(3, 3)
        to_heading = dyncom.heading_tilt(R) @ R.T  # R_yawᵀ: world → heading frame
        omega0 = math.sqrt(g1.GRAVITY / c[2])  # the floor is z = 0; the same height for both
        xi, xi_proxy = c[:2] + cdot[:2] / omega0, p[:2] + pdot[:2] / omega0
        com_err.append(np.linalg.norm(p - c))
        xcom_err.append(np.linalg.norm(xi_proxy - xi))
        offsets.append((to_heading @ (p - c))[:2])
        picked.append(onboard.compute(*simcom.onboard_inputs(data)).support_mode)
    return ProxyFrames(com_error=np.array(com_err), xcom_error=np.array(xcom_err),
                       heading_offset=np.array(offsets).reshape(-1, 2), picked=tuple(picked))


def format_proxy_table(title: str, s: ProxyErrorStats) -> str:
    """The proxy-error table in the paper's layout."""
    rule = "-" * 62
    row = "{:<34}{:>9.1f}{:>9.1f}{:>9.1f}"
    return "\n".join([
        f"{title} — {s.frames} frames",
        rule,
        f"{'Quantity (mm)':<34}{'mean':>9}{'P95':>9}{'max':>9}",
        rule,
        row.format("3D CoM position error", *s.com_error),
        row.format("Horizontal xCoM error", *s.xcom_error),
        rule,
        f"{'Fore–aft (AP) signed bias':<34}{s.ap_bias:>+9.1f}",
        f"{'Mediolateral (ML) signed bias':<34}{s.ml_bias:>+9.2f}"
        f"   (|ML| mean {s.ml_abs[0]:.1f}, P95 {s.ml_abs[1]:.1f})",
        rule,
    ])


# --------------------------------------------------------------------------------------------- driver


def run_com(cfg: ComCheckCfg) -> int:
    """Run ``ddc check com``, print its report, return the exit code (0 pass, 1 fail)."""
    errors = equivalence_errors(cfg.samples, cfg.seed)
    worst = max(errors.values())
    ok = worst <= cfg.tolerance
    print(f"On-board reconstruction vs simulator value — {cfg.samples} random states "
          f"(seed {cfg.seed}), support mask cycling left / right / double")
    print(f"  {'field':<14}{'max |on-board − sim|':>22}")
    for name, err in errors.items():
        print(f"  {name:<14}{err:>22.3e}")
    print(f"max abs error: {worst:.3e}  (tolerance {cfg.tolerance:.0e})  {'PASS' if ok else 'FAIL'}")
    print()

    poses = balance_poses(cfg, np.random.default_rng(cfg.seed))
    frames = proxy_frames(poses)
    single = np.array([p.kind == "single-leg" for p in poses], dtype=bool)
    counts = {k: sum(p.kind == k for p in poses) // cfg.velocity_draws
              for k in ("stand", "crouch", "single-leg")}
    agree = sum(p.stance == m for p, m in zip(poses, frames.picked))
    print("Proxy c̃ (mass-weighted link origins) vs true CoM c: "
          f"{counts['stand']} stand + {counts['crouch']} crouch + {counts['single-leg']} single-leg poses "
          f"= {sum(counts.values())} poses, × {cfg.velocity_draws} velocity draws = {len(poses)} frames")
    print("support foot flat on the floor, joint velocities with the support foot still; the on-board "
          f"support rule picks the intended stance in {agree}/{len(poses)} frames")
    print()
    if single.any():
        print(format_proxy_table("Single-leg frames", frames.stats(single)))
        print()
    print(format_proxy_table("All frames", frames.stats()))
    return 0 if ok else 1


CHECKS = {"com": (ComCheckCfg, run_com, "on-board dynamic CoM == simulator value; proxy vs true CoM table")}


PROG = "ddc check"


def parse(argv: list[str]) -> tuple[str, object]:
    """(check name, its config); raises `verbs.UsageError`."""
    subs = {name: (cfg_cls, summary) for name, (cfg_cls, _, summary) in CHECKS.items()}
    return verbs.parse_subcommand(subs, argv, prog=PROG, description="Numerical self-checks of the pure cores.")


@verbs.entry(PROG)
def main(argv: list[str]) -> int:
    """``ddc check <name> [options]``; returns the exit code."""
    name, cfg = parse(argv)
    return CHECKS[name][1](cfg)  # type: ignore[arg-type]  # the config class CHECKS pairs with this check

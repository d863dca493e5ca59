"""The generator's parts (trajectories, IK, collision geometry) and every validity rule on one generated
clip per class."""

from __future__ import annotations

import pathlib

import numpy as np
import pinocchio as pin
import pytest

from ddc.motions import classes
from ddc.motions.clip import clip_from_pinocchio, load_clip
from ddc.motions.collision import body_geometry
from ddc.motions.config import GeneratorCfg
from ddc.motions.generator import generate_clip
from ddc.motions.ik import FrameTargets, SupportFootIK
from ddc.motions.trajectory import keyed, minjerk, ramp
from ddc.motions.validity import measure_arrays, violations
from ddc.robot import feet, g1, kinematics, plant

CFG = GeneratorCfg()


# -- pieces -----------------------------------------------------------------------------------------


def test_minjerk_and_keyed_tracks_are_c2() -> None:
    s = minjerk(np.linspace(0.0, 1.0, 101))
    assert s[0] == 0.0 and s[-1] == 1.0 and np.all(np.diff(s) >= 0)
    track = keyed(200, [(0.0, 20.0, [0.0]), (60.0, 90.0, [1.0]), (150.0, 199.0, [-0.5])])[:, 0]
    assert track[:21].max() == 0.0 and np.allclose(track[60:91], 1.0) and np.allclose(track[150:], -0.5)
    for d in (np.diff(track, 2), np.diff(track, 3)):  # bounded 2nd and 3rd differences: no kinks, no jumps
        assert np.abs(d).max() < 0.01
    r = ramp(np.arange(10.0), 2.0, 6.0)
    assert r[2] == 0.0 and r[6] == 1.0 and r[9] == 1.0


def test_classes_bins_and_names() -> None:
    assert classes.classify(0.40, 0.10) == "P0F0"
    assert classes.classify(0.60, 0.30) == "P1F1"
    assert classes.classify(0.70, 0.60) == "P2F2"
    assert classes.classify(0.37, 0.30) is None and classes.classify(0.60, 0.70) is None
    assert classes.class_bins("P0F2") == (0, 2)
    assert len(classes.CLASS_NAMES) == 9
    with pytest.raises(ValueError, match="unknown class"):
        classes.class_bins("P3F0")


def _stand_pose() -> tuple[pin.SE3, pin.SE3]:
    left = pin.SE3(np.eye(3), np.array([0.0, 0.12, feet.SOLE_HEIGHT]))
    right = pin.SE3(np.eye(3), np.array([0.0, -0.12, feet.SOLE_HEIGHT]))
    return left, right


def test_ik_holds_the_support_foot_and_the_hard_constraints_exactly() -> None:
    left, right = _stand_pose()
    ik = SupportFootIK(0, left)
    model = kinematics.pin_model()
    data = model.createData()
    sole = np.asarray(left.act(feet.SOLE_CENTER_FOOT))
    targets = FrameTargets(com_xy=sole[:2] + [0.01, 0.003], posture=g1.DEFAULT_POSE, posture_weight=np.full(29, 1e-3),
                           pelvis_z=0.62, pelvis_z_weight=20.0, pelvis_rot=np.eye(3),
                           pelvis_rot_weight=np.array([0.1, 0.1, 0.5]), swing_pose=right)
    res = ik.solve(g1.DEFAULT_POSE, targets)
    assert res.constraint_residual < 1e-9
    pin.framesForwardKinematics(model, data, res.q)
    fl = data.oMf[model.getFrameId(g1.FOOT_BODIES[0])]
    fr = data.oMf[model.getFrameId(g1.FOOT_BODIES[1])]
    np.testing.assert_allclose(fl.translation, left.translation, atol=1e-12)  # exact by construction
    np.testing.assert_allclose(fl.rotation, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(fr.translation, right.translation, atol=1e-9)  # hard constraint, projected
    com = pin.centerOfMass(model, data, res.q)
    np.testing.assert_allclose(com[:2], sole[:2] + [0.01, 0.003], atol=1e-9)
    assert res.q[2] == pytest.approx(0.62, abs=0.01)
    lo, hi = kinematics.joint_limits()
    assert np.all(res.q[7:] >= lo) and np.all(res.q[7:] <= hi)


def test_collision_broadphase_matches_the_exhaustive_check() -> None:
    geo = body_geometry()
    assert geo.self_collisions(kinematics.mj_to_pin_q(plant.stand_qpos())) == []
    rng = np.random.default_rng(3)
    for _ in range(40):
        q = kinematics.random_configuration(rng)
        fast = set(geo.self_collisions(q))
        pin.computeCollisions(geo.geom_model, geo.geom_data, False)
        full = {geo.pairs[k] for k, r in enumerate(geo.geom_data.collisionResults) if r.isCollision()}
        assert fast == full
    low = geo.lowest_points(kinematics.mj_to_pin_q(plant.stand_qpos()))
    foot = [i for i, b in enumerate(geo.bodies) if b in g1.FOOT_BODIES and not np.isnan(low[i])]
    assert np.nanmin(low[foot]) == pytest.approx(0.0, abs=1e-9)  # the stand's lowest sphere touches the floor


def test_whole_clip_collision_sweep_matches_the_per_frame_check() -> None:
    geo = body_geometry()
    rng = np.random.default_rng(5)
    stand = kinematics.mj_to_pin_q(plant.stand_qpos())
    q = np.stack([kinematics.random_configuration(rng) if k % 3 else stand for k in range(45)])
    per_frame = [(k, hits[0]) for k in range(len(q)) if (hits := geo.self_collisions(q[k]))]
    assert 0 < len(per_frame) < len(q)  # the sample has colliding and free frames
    assert geo.sweep(q) == per_frame
    assert geo.sweep(q, first_only=True) == per_frame[:1]
    assert geo.sweep(np.stack([stand] * 5)) == []
    rot, pos = geo.placements_batch(q[:4])
    for k in range(4):
        geo.update(q[k])
        r, p = geo.placements()
        np.testing.assert_allclose(rot[k], r, atol=1e-12)
        np.testing.assert_allclose(pos[k], p, atol=1e-12)


def test_vectorized_polygon_distances_match_the_scalar_ones() -> None:
    from ddc.motions.validity import _signed_distances

    rng = np.random.default_rng(2)
    points, polys, want = [], [], []
    for _ in range(200):
        yaw = rng.uniform(-np.pi, np.pi)
        rot = pin.rpy.rpyToMatrix(0.0, 0.0, yaw)
        poly = feet.support_polygon_world(rng.uniform(-0.2, 0.2, 3), rot)[:, :2]
        point = poly.mean(axis=0) + rng.normal(0.0, 0.06, 2)  # inside and outside
        points.append(point)
        polys.append(poly)
        want.append(feet.signed_distance_to_polygon(point, poly))
    got = _signed_distances(np.array(points), np.array(polys))
    assert (np.array(want) > 0).any() and (np.array(want) < 0).any()
    np.testing.assert_allclose(got, want, atol=1e-15)


def test_vectorized_hull_distances_match_the_scalar_ones() -> None:
    from ddc.motions.validity import _hull_signed_distances

    rng = np.random.default_rng(3)
    points, clouds, want = [], [], []
    for n in range(300):  # two feet (double support), some side by side (collinear heels and toes)
        feet_xy = []
        for side in (1.0, -1.0):
            yaw = 0.0 if n % 3 == 0 else rng.uniform(-0.4, 0.4)
            x = 0.0 if n % 3 == 0 else rng.uniform(-0.05, 0.05)
            feet_xy.append(feet.support_polygon_world([x, side * rng.uniform(0.08, 0.15), 0.0],
                                                      pin.rpy.rpyToMatrix(0.0, 0.0, yaw))[:, :2])
        cloud = np.concatenate(feet_xy)
        point = cloud.mean(axis=0) + rng.normal(0.0, 0.1, 2)
        points.append(point)
        clouds.append(cloud)
        want.append(feet.signed_distance_to_polygon(point, feet.convex_hull_xy(cloud)))
    got = _hull_signed_distances(np.array(points), np.array(clouds))
    assert (np.array(want) > 0).sum() > 50 and (np.array(want) < 0).sum() > 50
    np.testing.assert_allclose(got, want, atol=1e-12)


# -- one clip per class: every validity rule --------------------------------------------------------


@pytest.fixture(scope="module")
def one_per_class(tmp_path_factory: pytest.TempPathFactory) -> dict[str, pathlib.Path]:
    out = tmp_path_factory.mktemp("one-per-class")
    paths = {}
    for ci, cls in enumerate(classes.CLASS_NAMES):
        o = generate_clip(0, cls, ci % 2, CFG)  # alternate the support side across classes
        d = o.design
        support = np.ones((o.q.shape[0], 2), np.uint8)
        support[d.ss_start : d.ss_end, 1 - d.support] = 0
        clip = clip_from_pinocchio(o.q, support=support, ss_window=(d.ss_start, d.ss_end),
                                   meta={"clip_id": cls, "class": cls, "side": classes.SIDES[d.support]})
        paths[cls] = out / f"{cls}.npz"
        clip.save(paths[cls])
    return paths


@pytest.mark.slow
@pytest.mark.parametrize("cls", classes.CLASS_NAMES)
def test_generated_clip_obeys_every_rule(one_per_class: dict[str, pathlib.Path], cls: str) -> None:
    clip = load_clip(one_per_class[cls])
    assert clip.num_frames == 249 and clip.fps == 50.0
    start, end = clip.ss_window
    assert 3.2 <= (end - start) / clip.fps <= 3.4  # the ≈ 3.3 s single-support window
    stance = 0 if clip.side == "left" else 1
    m = measure_arrays(clip.root_pos, clip.root_quat, clip.joint_pos, clip.support.astype(bool), clip.ss_window,
                       stance, clip.fps, CFG, collisions="all")
    assert violations(m, CFG) == []
    # each rule, spelled out
    assert m.phases_ok  # double → single (the stored window) → double support
    assert m.max_contact_slip < 1e-9  # support foot fixed: exact in the reference
    assert m.max_contact_tilt < 1e-9  # ... and flat on the floor (both feet in double support)
    assert m.min_floor_height > -1e-9  # nothing below the floor
    assert m.min_body_clearance >= CFG.min_body_clearance
    assert m.min_swing_clearance > 0.0  # the swing foot is off the floor throughout the window
    assert m.self_collision_frames == 0
    assert m.max_limit_violation <= 0.0
    assert m.min_com_margin_ss >= CFG.com_margin_ss  # true CoM inside the stance foot's polygon
    assert m.min_com_margin_ds >= CFG.com_margin_ds  # ... and inside the two-foot hull in double support
    assert m.max_joint_vel_fraction <= CFG.max_joint_vel_fraction
    assert m.max_joint_acc <= CFG.max_joint_acc
    assert classes.classify(m.pelvis_height, m.swing_height) == cls
    # in double support the swing foot's ankle stands at the sole height: flat on the floor
    ankle = clip.derived.keypoint_pos[:, g1.KEYPOINT_BODIES.index(g1.FOOT_BODIES[1 - stance])]
    np.testing.assert_allclose(ankle[:start, 2], feet.SOLE_HEIGHT, atol=1e-9)
    np.testing.assert_allclose(ankle[end:, 2], feet.SOLE_HEIGHT, atol=1e-9)


def test_same_seed_same_clip_and_different_clips_differ() -> None:
    a = generate_clip(0, "P2F0", 0, CFG)
    b = generate_clip(0, "P2F0", 0, CFG)
    assert a.q.tobytes() == b.q.tobytes()
    c = generate_clip(0, "P2F0", 2, CFG)
    assert np.abs(a.q[:, 7:] - c.q[:, 7:]).max() > 0.1  # another index is another motion, not a copy

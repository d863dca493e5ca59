"""The dataset card (`ddc motions card`): what the set holds, how valid it is, and a picture of it."""

from __future__ import annotations

import pathlib
from collections import Counter
from typing import Any

import numpy as np

from ddc.motions import classes
from ddc.motions.dataset import MotionSet


def card_text(ms: MotionSet) -> str:
    """The printed card."""
    m = ms.manifest
    entries = ms.entries
    lines = [f"motion set {ms.root}", f"  {len(entries)} clips, generator v{m['generator_version']}, seed {m['seed']}, "
             f"config {m['config_hash'][:12]}, built in {m['build_seconds']:.0f} s", ""]
    count = Counter((e.clip_class, e.side) for e in entries)
    lines.append("class × support side           left  right  total   pelvis mean (m)      swing-foot mean (m)")
    for cls in classes.CLASS_NAMES:
        mine = [e for e in entries if e.clip_class == cls]
        p = [e.pelvis_height for e in mine] or [np.nan]
        f = [e.swing_height for e in mine] or [np.nan]
        lines.append(f"  {cls}  {classes.class_label(cls):<22} {count[(cls, 'left')]:>4}  {count[(cls, 'right')]:>5}"
                     f"  {len(mine):>5}   {min(p):.3f} – {max(p):.3f}      {min(f):.3f} – {max(f):.3f}")
    sides = Counter(e.side for e in entries)
    lines.append(f"  total{'':<25}{sides['left']:>4}  {sides['right']:>5}  {len(entries):>5}")
    pelvis = np.array([e.pelvis_height for e in entries])
    swing = np.array([e.swing_height for e in entries])
    corr = float(np.corrcoef(pelvis, swing)[0, 1]) if len(entries) > 2 else float("nan")
    lines += ["", f"axis correlation (pelvis height vs swing-foot height): {corr:+.3f}   (paper: +0.03; aim |r| < 0.1)"]
    split = Counter(e.split for e in entries)
    lines.append(f"splits: train {split['train']}, val {split['val']}, test {split['test']}  (seed {m['split_seed']})")
    meas = [e.summary.get("measures", {}) for e in entries]
    if meas and meas[0]:
        def agg(key: str, fn: Any) -> float:
            return float(fn([x[key] for x in meas]))

        lines += [
            "",
            "validity (worst clip):",
            f"  min CoM margin, single support   {agg('min_com_margin_ss', min) * 1000:7.1f} mm inside the stance "
            "foot",
            f"  min CoM margin, double support   {agg('min_com_margin_ds', min) * 1000:7.1f} mm inside the two-foot "
            "hull",
            f"  min body clearance to the floor  {agg('min_body_clearance', min) * 1000:7.1f} mm (links other than "
            "feet)",
            f"  min floor height of any geometry {agg('min_floor_height', min) * 1000:7.1f} mm (≥ 0: no penetration)",
            f"  max support-foot slip            {agg('max_contact_slip', max) * 1000:7.4f} mm",
            f"  self-collision frames            {int(agg('self_collision_frames', max)):7d}",
            f"  max joint-limit violation        {agg('max_limit_violation', max):7.4f} rad",
            f"  max joint velocity               {agg('max_joint_vel_fraction', max) * 100:7.1f} % of the motor limit",
            f"  max joint acceleration           {agg('max_joint_acc', max):7.1f} rad/s²",
        ]
    gen = [(e.clip_class, e.summary.get("attempts", 1), e.summary.get("seconds", 0.0)) for e in entries]
    lines += ["", "what it took (IK solves per accepted clip, seconds per clip), per class:"]
    for cls in classes.CLASS_NAMES:
        made = [g for g in gen if g[0] == cls]
        if made:
            att = np.array([g[1] for g in made])
            sec = np.array([g[2] for g in made])
            lines.append(f"  {cls}: acceptance {len(att) / att.sum() * 100:5.1f} %  ({att.mean():5.1f} solves/clip), "
                         f"{sec.mean():6.1f} s/clip")
    return "\n".join(lines)


def _skeleton_edges() -> list[tuple[str, str]]:
    from xml.etree import ElementTree

    from ddc.robot import assets

    root = ElementTree.fromstring(assets.urdf_text())
    return [(j.find("parent").attrib["link"], j.find("child").attrib["link"])  # type: ignore[union-attr]
            for j in root.iter("joint") if j.find("parent") is not None]


def write_card_png(ms: MotionSet, path: str | pathlib.Path) -> pathlib.Path:
    """Scatter of the two axes with the bin edges, and one stick-figure pose per class (mid single
    support), drawn with matplotlib (no OpenGL needed)."""
    import pinocchio as pin
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from ddc.robot.kinematics import mj_to_pin_q, pin_model

    path = pathlib.Path(path)
    fig = Figure(figsize=(16, 9), dpi=110)
    FigureCanvasAgg(fig)
    grid = fig.add_gridspec(2, 9, height_ratios=[1.0, 1.3], hspace=0.12, wspace=0.0, left=0.02, right=0.98)
    ax = fig.add_subplot(grid[0, 2:7])
    colors = {"left": "#1f77b4", "right": "#d62728"}
    for side in ("left", "right"):
        e = [x for x in ms.entries if x.side == side]
        ax.scatter([x.pelvis_height for x in e], [x.swing_height for x in e], s=10, alpha=0.6, c=colors[side],
                   label=f"{side} support ({len(e)})")
    for v in classes.PELVIS_EDGES:
        ax.axvline(v, color="0.5", lw=0.8, ls="--")
    for v in classes.FOOT_EDGES:
        ax.axhline(v, color="0.5", lw=0.8, ls="--")
    ax.set_xlabel("mean pelvis height over the clip (m)")
    ax.set_ylabel("mean swing-foot height over the clip (m)")
    pelvis = np.array([x.pelvis_height for x in ms.entries])
    swing = np.array([x.swing_height for x in ms.entries])
    corr = float(np.corrcoef(pelvis, swing)[0, 1]) if len(pelvis) > 2 else float("nan")
    ax.set_title(f"{len(ms)} clips, 9 classes — axis correlation {corr:+.3f}")
    ax.legend(loc="upper right", fontsize=8)
    model = pin_model()
    data = model.createData()
    names = [f.name for f in model.frames]
    edges = [(names.index(a), names.index(b)) for a, b in _skeleton_edges() if a in names and b in names]
    for col, cls in enumerate(classes.CLASS_NAMES):
        a3 = fig.add_subplot(grid[1, col], projection="3d")
        mine = [x for x in ms.entries if x.clip_class == cls]
        a3.set_title(cls, fontsize=9)
        a3.set_axis_off()
        if not mine:
            continue
        clip = ms.clip(mine[0].clip_id)
        frame = (clip.ss_window[0] + clip.ss_window[1]) // 2
        pin.framesForwardKinematics(model, data, mj_to_pin_q(clip.qpos(frame)))
        pts = np.array([data.oMf[i].translation for i in range(len(names))])
        for a, b in edges:
            a3.plot(*zip(pts[a], pts[b]), color="#333333", lw=1.2)
        a3.scatter(*pts[[names.index("pelvis")]].T, color="#2ca02c", s=12)
        c = pin.centerOfMass(model, data, mj_to_pin_q(clip.qpos(frame)))
        a3.plot([c[0], c[0]], [c[1], c[1]], [0, c[2]], color="#ff7f0e", lw=0.8)
        mid = pts[:, :2].mean(axis=0)
        a3.set_xlim(mid[0] - 0.35, mid[0] + 0.35)
        a3.set_ylim(mid[1] - 0.35, mid[1] + 0.35)
        a3.set_zlim(0, 1.35)
        a3.set_box_aspect((0.7, 0.7, 1.25), zoom=1.3)
        a3.view_init(elev=6, azim=-70)
        a3.plot([mid[0] - 0.3, mid[0] + 0.3], [mid[1], mid[1]], [0, 0], color="0.6", lw=0.8)
    fig.suptitle("DDC stratified single-leg motion set — one pose per class at mid single support "
                 "(orange: CoM over the floor)", fontsize=11)
    fig.savefig(path)
    return path

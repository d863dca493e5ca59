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
    lines += ["", *coverage_lines(ms)]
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

        from ddc.motions.config import GeneratorCfg
        from ddc.motions.validity import ClipMeasures, violations

        gcfg = GeneratorCfg.from_dict(m.get("generator", {}))
        names = {f for f in ClipMeasures.__dataclass_fields__}
        valid = sum(1 for x in meas if not violations(ClipMeasures(**{k: v for k, v in x.items() if k in names}),
                                                      gcfg))
        lines += [
            "",
            f"validity: {valid}/{len(meas)} clips pass every rule (as measured at build; `ddc motions check` "
            "re-measures every file)",
            f"  min CoM margin, single support   {agg('min_com_margin_ss', min) * 1000:7.1f} mm inside the stance "
            f"foot (rule ≥ {gcfg.com_margin_ss * 1000:.0f})",
            f"  min CoM margin, double support   {agg('min_com_margin_ds', min) * 1000:7.1f} mm inside the two-foot "
            f"hull (rule ≥ {gcfg.com_margin_ds * 1000:.0f})",
            f"  min body clearance to the floor  {agg('min_body_clearance', min) * 1000:7.1f} mm (links other than "
            f"the feet; rule ≥ {gcfg.min_body_clearance * 1000:.0f})",
            f"  min floor height of any geometry {agg('min_floor_height', min) * 1000:7.3f} mm (≥ 0: no penetration)",
            f"  max support-foot slip            {agg('max_contact_slip', max) * 1000:7.1e} mm (fixed by "
            "construction)",
            f"  max support-foot tilt            {agg('max_contact_tilt', max) * 1000:7.1e} mm (flat on the floor)",
            f"  self-collision frames            {int(agg('self_collision_frames', max)):7d}   (real meshes, coal)",
            f"  max joint-limit violation        {agg('max_limit_violation', max):7.4f} rad (≤ 0: within limits)",
            f"  max joint velocity               {agg('max_joint_vel', max):7.1f} rad/s, "
            f"{agg('max_joint_vel_fraction', max) * 100:.0f} % of the motor limit "
            f"(rule ≤ {gcfg.max_joint_vel_fraction * 100:.0f} %)",
            f"  max joint acceleration           {agg('max_joint_acc', max):7.1f} rad/s² "
            f"(rule ≤ {gcfg.max_joint_acc:.0f})",
        ]
    lines += ["", "what it took, per class (rejection sampling against the class bin, targets drawn inside it):",
              "  class  accepted / IK attempts   designs drawn / clip   wall s / clip"]
    for cls in classes.CLASS_NAMES:
        made = [e.summary for e in entries if e.clip_class == cls]
        if made:
            att = np.array([x.get("attempts", 1) for x in made], dtype=float)
            draws = np.array([x.get("draws", 1) for x in made], dtype=float)
            sec = np.array([x.get("seconds", 0.0) for x in made], dtype=float)
            lines.append(f"  {cls}   {len(att) / att.sum() * 100:6.1f} % ({att.mean():4.1f} per clip)   "
                         f"{draws.mean():8.1f}             {sec.mean():6.1f}")
    return "\n".join(lines)


def coverage_lines(ms: MotionSet) -> list[str]:
    """Per class and axis: the bin, the covered range (min – max of the per-clip means), the quartiles,
    and the share of the bin the range spans; then why a class stops short of its bin."""
    from ddc.motions.config import CLASS_LIMITS

    lines = ["coverage per class: per-clip means against the bin (covered = (max − min) / bin width)",
             "  class  axis    bin (m)        covered (m)      q1 / median / q3 (m)    covered"]
    for cls in classes.CLASS_NAMES:
        mine = [e for e in ms.entries if e.clip_class == cls]
        if not mine:
            continue
        (p_lo, p_hi), (f_lo, f_hi) = classes.bin_range(cls)
        for axis, values, lo, hi in (("pelvis", [e.pelvis_height for e in mine], p_lo, p_hi),
                                     ("swing", [e.swing_height for e in mine], f_lo, f_hi)):
            v = np.asarray(values)
            q1, med, q3 = np.quantile(v, [0.25, 0.5, 0.75])
            share = (v.max() - v.min()) / (hi - lo)
            lines.append(f"  {cls if axis == 'pelvis' else '':<5}  {axis:<6}  {lo:.2f} – {hi:.2f}    "
                         f"{v.min():.3f} – {v.max():.3f}    {q1:.3f} / {med:.3f} / {q3:.3f}     {share:5.0%}")
    limits = [(c, why) for c, why in CLASS_LIMITS if any(e.clip_class.startswith(c) for e in ms.entries)]
    if limits:
        lines.append("  where a class stops short of its bin:")
        lines += [f"    {c}: {why}" for c, why in limits]
    return lines


_LEG_LINKS = ("hip_pitch_link", "hip_roll_link", "hip_yaw_link", "knee_link", "ankle_pitch_link", "ankle_roll_link")


def _representative(ms: MotionSet, cls: str) -> Any:
    """The clip of a class nearest to the class's median (pelvis, swing) point."""
    mine = [e for e in ms.entries if e.clip_class == cls]
    if not mine:
        return None
    p = np.median([e.pelvis_height for e in mine])
    f = np.median([e.swing_height for e in mine])
    return min(mine, key=lambda e: (e.pelvis_height - p) ** 2 + (e.swing_height - f) ** 2)


def write_card_png(ms: MotionSet, path: str | pathlib.Path) -> pathlib.Path:
    """The card's figure: the two class axes (scatter, bin edges, class counts) and a 3 × 3 grid of
    stick-figure poses laid out like the bins (columns: pelvis bin, rows: swing-foot bin, high at the
    top), each the class's median clip at mid single support — drawn with matplotlib from forward
    kinematics (no OpenGL needed). Stance leg blue, swing leg orange, CoM projection and the stance
    foot's support polygon green."""
    import pinocchio as pin
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from ddc.robot import feet
    from ddc.robot.kinematics import mj_to_pin_q, pin_model

    path = pathlib.Path(path)
    fig = Figure(figsize=(17, 9), dpi=110)
    FigureCanvasAgg(fig)
    outer = fig.add_gridspec(1, 2, width_ratios=[1.0, 1.25], left=0.05, right=0.99, top=0.9, bottom=0.08,
                             wspace=0.08)
    ax = fig.add_subplot(outer[0, 0])
    colors = {"left": "#1f77b4", "right": "#d62728"}
    for side in ("left", "right"):
        e = [x for x in ms.entries if x.side == side]
        ax.scatter([x.pelvis_height for x in e], [x.swing_height for x in e], s=9, alpha=0.55, c=colors[side],
                   linewidths=0, label=f"{side} support ({len(e)})")
    for v in classes.PELVIS_EDGES:
        ax.axvline(v, color="0.45", lw=0.8, ls="--")
    for v in classes.FOOT_EDGES:
        ax.axhline(v, color="0.45", lw=0.8, ls="--")
    count = Counter(e.clip_class for e in ms.entries)
    for cls in classes.CLASS_NAMES:
        (p0, _), (_, f1) = classes.bin_range(cls)
        ax.text(p0 + 0.004, f1 - 0.006, f"{cls}  n={count[cls]}", fontsize=8, va="top", color="0.25")
    ax.set_xlim(classes.PELVIS_EDGES[0] - 0.01, classes.PELVIS_EDGES[-1] + 0.01)
    ax.set_ylim(classes.FOOT_EDGES[0] - 0.02, classes.FOOT_EDGES[-1] + 0.02)
    ax.set_xlabel("mean pelvis height over the clip (m)")
    ax.set_ylabel("mean swing-foot (sole-centre) height over the clip (m)")
    pelvis = np.array([x.pelvis_height for x in ms.entries])
    swing = np.array([x.swing_height for x in ms.entries])
    corr = float(np.corrcoef(pelvis, swing)[0, 1]) if len(pelvis) > 2 else float("nan")
    ax.set_title(f"{len(ms)} clips in 9 classes — axis correlation r = {corr:+.3f}", fontsize=11)
    ax.legend(loc="lower right", fontsize=8, framealpha=0.9)

    model = pin_model()
    data = model.createData()
    poses = outer[0, 1].subgridspec(3, 3, wspace=0.0, hspace=0.3)
    for cls in classes.CLASS_NAMES:
        pb, fb = classes.class_bins(cls)
        a3 = fig.add_subplot(poses[2 - fb, pb], projection="3d")
        a3.set_axis_off()
        entry = _representative(ms, cls)
        if entry is None:
            a3.set_title(f"{cls}: no clip", fontsize=9)
            continue
        clip = ms.clip(entry.clip_id)
        frame = (clip.ss_window[0] + clip.ss_window[1]) // 2
        q = mj_to_pin_q(clip.qpos(frame))
        pin.framesForwardKinematics(model, data, q)

        def at(name: str, offset: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> Any:
            return np.asarray(data.oMf[model.getFrameId(name)].act(np.asarray(offset)))

        stance = clip.side
        neck = 0.5 * (at("left_shoulder_roll_link") + at("right_shoulder_roll_link"))
        body = [[at("left_hip_roll_link"), at("pelvis"), at("right_hip_roll_link")],
                [at("pelvis"), at("torso_link"), neck, at("head_link", (0.0, 0.0, 0.42))]]
        for side in ("left", "right"):
            body.append([neck, at(f"{side}_shoulder_roll_link"), at(f"{side}_elbow_link"),
                         at(f"{side}_wrist_roll_link"), at(f"{side}_rubber_hand")])
        for chain in body:
            a3.plot(*np.array(chain).T, color="#3a3a3a", lw=1.6, solid_capstyle="round")
        for side in ("left", "right"):
            color = "#1f5fa8" if side == stance else "#e8781e"
            leg = [at(f"{side}_hip_roll_link"), at(f"{side}_knee_link"), at(f"{side}_ankle_roll_link")]
            a3.plot(*np.array(leg).T, color=color, lw=2.4, solid_capstyle="round")
            m = data.oMf[model.getFrameId(f"{side}_ankle_roll_link")]
            sole = feet.support_polygon_world(m.translation, m.rotation)
            a3.plot(*np.vstack([sole, sole[:1]]).T, color=color, lw=1.4)
            a3.plot(*np.array([leg[-1], sole[2:].mean(axis=0)]).T, color=color, lw=1.4)
        com = pin.centerOfMass(model, data, q)
        a3.plot([com[0], com[0]], [com[1], com[1]], [0.0, com[2]], color="#2ca02c", lw=0.9, ls=":")
        a3.scatter([com[0]], [com[1]], [0.0], color="#2ca02c", s=12)
        a3.scatter([com[0]], [com[1]], [com[2]], color="#2ca02c", s=16)
        c = np.array([com[0], com[1]])
        for x in np.linspace(-0.4, 0.4, 5):
            a3.plot([c[0] + x] * 2, [c[1] - 0.4, c[1] + 0.4], [0, 0], color="0.88", lw=0.6)
            a3.plot([c[0] - 0.4, c[0] + 0.4], [c[1] + x] * 2, [0, 0], color="0.88", lw=0.6)
        a3.set_xlim(c[0] - 0.42, c[0] + 0.42)
        a3.set_ylim(c[1] - 0.42, c[1] + 0.42)
        a3.set_zlim(0.0, 1.2)
        a3.set_box_aspect((0.84, 0.84, 1.2), zoom=1.4)
        a3.view_init(elev=12, azim=-58)
        a3.text2D(0.5, 0.99, f"{cls} · {classes.class_label(cls)}", transform=a3.transAxes, ha="center",
                  va="top", fontsize=8.5, weight="bold")
        a3.text2D(0.5, -0.07, f"pelvis {entry.pelvis_height:.2f} m · foot {entry.swing_height:.2f} m · "
                  f"{stance} support", transform=a3.transAxes, ha="center", va="bottom", fontsize=7.5,
                  color="0.3")
    fig.text(0.765, 0.935, "each class's median clip at mid single support\ncolumns: pelvis bin (taller →) · "
             "rows: swing-foot bin (higher ↑) · stance leg blue, swing leg orange, CoM green", ha="center",
             fontsize=9.5, color="0.2", linespacing=1.5)
    fig.suptitle("DDC stratified single-leg motion set", fontsize=13, x=0.27, y=0.975)
    fig.savefig(path)
    return path

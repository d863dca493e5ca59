"""Print the generated tables of docs/robot.md from the code (the joint table and the observation layouts).

    PYTHONPATH=. python docs/gen_tables.py joints
    PYTHONPATH=. python docs/gen_tables.py obs
    PYTHONPATH=. python docs/gen_tables.py topics

Paste the output between the matching ``<!-- generated: ... -->`` markers in docs/; never edit
those numbers by hand.
"""

from __future__ import annotations

import sys


def joints() -> None:
    """Joint order, motor type, armature, effort, speed, gains, action scale, default pose, URDF limits."""
    from ddc.robot import g1, kinematics

    lo, hi = kinematics.joint_limits()
    print("| # | joint | motor | armature kg·m² | effort N·m | speed rad/s | kp N·m/rad | kd N·m·s/rad "
          "| action scale rad | default rad | lower rad | upper rad |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for i, name in enumerate(g1.JOINT_NAMES):
        m = g1.MOTORS[i]
        print(f"| {i} | `{name}` | {m.name} | {g1.ARMATURE[i]:.9g} | {g1.EFFORT_LIMIT[i]:g} | "
              f"{g1.VELOCITY_LIMIT[i]:g} | {g1.KP[i]:.4f} | {g1.KD[i]:.4f} | {g1.ACTION_SCALE[i]:.6f} | "
              f"{g1.DEFAULT_POSE[i]:g} | {lo[i]:.5f} | {hi[i]:.5f} |")


def obs() -> None:
    """The actor and critic layouts of ddc.controller.obs: term, slice, size."""
    from ddc.controller.obs import ACTOR_LAYOUT, CRITIC_LAYOUT

    for layout in (ACTOR_LAYOUT, CRITIC_LAYOUT):
        print(f"`{layout.name}` v{layout.version}, {layout.dim} dims:\n")
        print("| term | slice | dims |")
        print("|---|---|---|")
        for term, sl in layout.slices().items():
            print(f"| `{term}` | {sl.start}:{sl.stop} | {sl.stop - sl.start} |")
        print()


def topics() -> None:
    """The topic registry of ddc.runtime.topics: name, key, message, QoS, who writes and reads."""
    from ddc.runtime.topics import TOPICS

    print("| name | key | message | priority | congestion | express | writers → readers; rate |")
    print("|---|---|---|---|---|---|---|")
    for t in TOPICS.values():
        qos = ("—", "—", "—") if t.kind == "liveliness" else (t.priority, t.congestion, "yes" if t.express else "no")
        print(f"| `{t.name}` | `{t.key}` | {t.message or '(liveliness token)'} | {' | '.join(qos)} | {t.doc} |")


TABLES = {"joints": joints, "obs": obs, "topics": topics}

if __name__ == "__main__":
    what = sys.argv[1] if len(sys.argv) > 1 else ""
    if what not in TABLES:
        print(f"usage: python docs/gen_tables.py {'|'.join(TABLES)}", file=sys.stderr)
        sys.exit(2)
    TABLES[what]()

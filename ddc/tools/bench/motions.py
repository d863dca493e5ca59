"""``ddc bench motions``: the motion-set build from nothing — wall time, CPU-seconds and where the attempts
go per class — against the raw ``mj_step`` rate measured in the same run (the build time expressed in
mj_step-equivalents is comparable across machines; the target is ≤ 2 minutes for 900 clips on 2 cores).
"""

from __future__ import annotations

import json
import os
import pathlib
import resource
import tempfile
import time
from collections import Counter, defaultdict
from typing import Any

from ddc.tools.bench.model import mj_step_rate
from ddc.tools.bench.timing import table


def _cpu_seconds() -> float:
    """CPU-seconds (user + system) of this process and its waited-for children so far."""
    own = resource.getrusage(resource.RUSAGE_SELF)
    kids = resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime


def main(*, per_class: int = 100, workers: int = 2, classes: tuple[str, ...] = (), out: str = "") -> int:
    from ddc.motions.config import MotionsCfg
    from ddc.motions.dataset import build

    print("measuring raw mj_step ...", flush=True)
    raw = mj_step_rate(1.0)
    with tempfile.TemporaryDirectory() as tmp:
        target = pathlib.Path(out) if out else pathlib.Path(tmp) / "set"
        cfg = MotionsCfg(per_class=per_class, workers=workers, classes=classes, out=target, force=True)
        c0, t0 = _cpu_seconds(), time.perf_counter()
        build(cfg)
        wall, cpu = time.perf_counter() - t0, _cpu_seconds() - c0
        manifest = json.loads((target / "manifest.json").read_text())
    clips = manifest["clips"]
    n = len(clips)
    cores = os.cpu_count() or 1
    rows = [
        ("raw mj_step (same run)", f"{raw:,.0f} steps/s", "one core"),
        (f"build {n} clips from nothing", f"{wall:.1f} s",
         f"{workers} worker(s) on {cores} core(s); = {wall * raw / 1e6:.1f} M mj_step-equivalents"),
        ("CPU-seconds (all processes)", f"{cpu:.1f} CPU-s", f"{cpu / max(n, 1):.3f} CPU-s per clip "
         "(less sensitive to other load than wall time)"),
        ("900 clips at this rate, 2 workers", f"{900 * wall / max(n, 1):.0f} s",
         "target ≤ 120 s on 2 cores"),
        ("900 clips at this CPU rate, 2 idle cores", f"{900 * cpu / max(n, 1) / 2:.0f} s",
         "CPU-s / 2: the wall time of two cores not shared with other work (target ≤ 120 s)"),
    ]
    print(table(rows, "ddc bench motions — the stratified single-leg motion set, built from nothing"))
    per: dict[str, list[dict[str, Any]]] = defaultdict(list)
    for c in clips:
        per[c["class"]].append(c)
    crows = []
    for cls in sorted(per):
        group = per[cls]
        rejected: Counter[str] = Counter()
        for c in group:
            rejected.update(c["rejections"])
        attempts = sum(int(c["attempts"]) for c in group)
        draws = sum(int(c["draws"]) for c in group)
        secs = sum(float(c.get("cpu_seconds", c["seconds"])) for c in group)
        top = ", ".join(f"{k} {v}" for k, v in rejected.most_common(3))
        crows.append((cls, f"{secs / len(group):.2f} CPU-s/clip",
                      f"{len(group) / attempts:.0%} of IK attempts accepted, {draws / len(group):.1f} designs/clip; "
                      f"top rejections: {top or 'none'}"))
    print()
    print(table(crows, "per class (CPU time of the worker per clip)"))
    return 0

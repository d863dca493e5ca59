"""``ddc motions build | card | check`` — the stratified single-leg motion set."""

from __future__ import annotations

import argparse
import pathlib
import sys
import time

from ddc.cfgcli import add_config_args, config_from_args
from ddc.motions.config import MotionsCfg


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="ddc motions", description=__doc__)
    sub = parser.add_subparsers(dest="what", required=True)
    b = sub.add_parser("build", help="generate (or reuse) the 900-clip set; --per-class N for a reduced one")
    add_config_args(b, MotionsCfg)
    c = sub.add_parser("card", help="print the dataset card and write its PNG")
    c.add_argument("--dir", type=pathlib.Path, default=None, help="motion set folder (default: the default build)")
    c.add_argument("--png", type=pathlib.Path, default=None, help="PNG path (default: <dir>/card.png)")
    k = sub.add_parser("check", help="re-validate every clip file (hash and every validity rule)")
    k.add_argument("--dir", type=pathlib.Path, default=None, help="motion set folder")
    args = parser.parse_args(argv)
    from ddc.motions.clip import MotionError
    from ddc.motions.dataset import build, open_motion_set

    try:
        if args.what == "build":
            cfg = config_from_args(MotionsCfg, args)
            t0 = time.perf_counter()
            out = build(cfg)
            print(f"motion set: {out} ({time.perf_counter() - t0:.1f} s)")
            return 0
        ms = open_motion_set(args.dir, build_missing=False)
        if args.what == "card":
            from ddc.motions.card import card_text, write_card_png

            print(card_text(ms))
            png = write_card_png(ms, args.png or ms.root / "card.png")
            print(f"\ncard figure: {png}")
            return 0
        from ddc.motions.validate import check_set

        bad = check_set(ms)
        for line in bad:
            print(line)
        print(f"{len(ms) - len(bad)}/{len(ms)} clips valid")
        return 1 if bad else 0
    except MotionError as exc:
        print(f"ddc motions: {exc}", file=sys.stderr)
        return 2

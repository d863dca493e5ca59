"""``ddc motions build | card | check`` — the stratified single-leg motion set."""

from __future__ import annotations

import pathlib
import time
from dataclasses import dataclass
from typing import Annotated, Any

from ddc import verbs
from ddc.motions.config import MotionsCfg

PROG = "ddc motions"
DESCRIPTION = "Build, inspect and re-validate the stratified single-leg motion set."


@dataclass(frozen=True, kw_only=True)
class CardCfg:
    """Print the dataset card and write its PNG."""

    dir: Annotated[pathlib.Path | None, verbs.OPT_PATH] = None
    """Motion-set folder (default: the default build)."""
    png: Annotated[pathlib.Path | None, verbs.OPT_PATH] = None
    """PNG path (default: <dir>/card.png)."""


@dataclass(frozen=True, kw_only=True)
class CheckCfg:
    """Re-validate every clip file (hash and every validity rule)."""

    dir: Annotated[pathlib.Path | None, verbs.OPT_PATH] = None
    """Motion-set folder (default: the default build)."""


SUBCOMMANDS: dict[str, tuple[type, str]] = {
    "build": (MotionsCfg, "generate (or reuse) the 900-clip set; --per-class N for a reduced one"),
    "card": (CardCfg, "print the dataset card and write its PNG"),
    "check": (CheckCfg, "re-validate every clip file (hash and every validity rule)"),
}


def parse(argv: list[str]) -> tuple[str, Any]:
    """(subcommand, its config); raises `verbs.UsageError`."""
    return verbs.parse_subcommand(SUBCOMMANDS, argv, prog=PROG, description=DESCRIPTION)


@verbs.entry(PROG)
def main(argv: list[str]) -> int:
    what, cfg = parse(argv)
    from ddc.motions.clip import MotionError
    from ddc.motions.dataset import build, open_motion_set

    try:
        if what == "build":
            t0 = time.perf_counter()
            out = build(cfg)
            print(f"motion set: {out} ({time.perf_counter() - t0:.1f} s)")
            return 0
        ms = open_motion_set(cfg.dir, build_missing=False)
        if what == "card":
            from ddc.motions.card import card_text, write_card_png

            print(card_text(ms))
            png = write_card_png(ms, cfg.png or ms.root / "card.png")
            print(f"\ncard figure: {png}")
            return 0
        from ddc.motions.validate import check_set

        bad = check_set(ms)
        for line in bad:
            print(line)
        print(f"{len(ms) - len(bad)}/{len(ms)} clips valid")
        return 1 if bad else 0
    except MotionError as exc:
        raise verbs.UsageError(str(exc), prog=PROG) from None

"""``ddc export CKPT`` — a training checkpoint to the deployable ONNX actor (normalizer baked in, the
controller's contract, step and training reward in the metadata)."""

from __future__ import annotations

import pathlib
from dataclasses import dataclass
from typing import Annotated, Any

from ddc import verbs

PROG = "ddc export"


@dataclass(frozen=True, kw_only=True)
class ExportCfg:
    """Export one checkpoint."""

    ckpt: Annotated[pathlib.Path, verbs.POSITIONAL]
    """The checkpoint (``runs/<name>/checkpoints/ckpt_<update>.pt``)."""
    out: Annotated[pathlib.Path | None, verbs.DOC_DEFAULT] = None
    """Output ``.onnx`` (default: next to the checkpoint)."""


def parse(argv: list[str]) -> Any:
    """The parsed command line; raises `verbs.UsageError`."""
    return verbs.parse(ExportCfg, argv, prog=PROG, description=__doc__)


@verbs.entry(PROG)
def main(argv: list[str]) -> int:
    cfg = parse(argv)
    from ddc.trainer.export import export_checkpoint

    try:
        path = export_checkpoint(cfg.ckpt, cfg.out)
    except (FileNotFoundError, ValueError, KeyError) as exc:
        raise verbs.UsageError(str(exc), prog=PROG) from None
    print(path)
    return 0

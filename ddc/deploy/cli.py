"""``ddc export CKPT`` — a training checkpoint to the deployable ONNX actor (normalizer baked in, the
controller's contract, step and training reward in the metadata)."""

from __future__ import annotations

import pathlib
import sys
from dataclasses import dataclass

import tyro


@dataclass(frozen=True, kw_only=True)
class ExportCfg:
    """Export one checkpoint."""

    ckpt: tyro.conf.Positional[pathlib.Path]
    """The checkpoint (``runs/<name>/checkpoints/ckpt_<update>.pt``)."""
    out: pathlib.Path | None = None
    """Output ``.onnx`` (default: next to the checkpoint)."""


def main(argv: list[str] | None = None) -> int:
    cfg = tyro.cli(ExportCfg, args=argv, prog="ddc export", description=__doc__)
    from ddc.deploy.export import export_checkpoint

    try:
        path = export_checkpoint(cfg.ckpt, cfg.out)
    except (FileNotFoundError, ValueError, KeyError) as exc:
        print(f"ddc export: {exc}", file=sys.stderr)
        return 2
    print(path)
    return 0

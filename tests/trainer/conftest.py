"""A tiny real motion set for the trainer's tests: one class, one clip per support side (both train)."""

from __future__ import annotations

import pathlib

import pytest

from ddc.motions.config import MotionsCfg
from ddc.motions.dataset import build


@pytest.fixture(scope="session")
def motions(tmp_path_factory: pytest.TempPathFactory) -> str:
    out: pathlib.Path = tmp_path_factory.mktemp("trainer-motions") / "set"
    return str(build(MotionsCfg(per_class=2, classes=("P2F0",), out=out, workers=1, progress=False)))

"""Where the G1 description lives: the URDF and meshes shipped by PyPI's ``example-robot-data``."""

from __future__ import annotations

import functools
import pathlib
import sys

URDF_NAME = "g1_29dof_rev_1_0.urdf"
PACKAGE_PREFIX = "package://example-robot-data/robots/g1_description/meshes/"


class AssetError(FileNotFoundError):
    """The G1 description files cannot be found."""


@functools.cache
def description_dir() -> pathlib.Path:
    """The ``g1_description`` folder of the installed example-robot-data package.

    The package is a cmeel wheel: data only, no Python module; its files sit under
    ``site-packages/cmeel.prefix/share/example-robot-data/robots``.
    """
    candidates = [
        pathlib.Path(entry) / "cmeel.prefix/share/example-robot-data/robots/g1_description"
        for entry in sys.path
        if entry
    ]
    for folder in candidates:
        if (folder / "urdf" / URDF_NAME).is_file():
            return folder
    raise AssetError(
        f"{URDF_NAME} not found: is example-robot-data installed in this environment? "
        "(run `make setup`); looked under cmeel.prefix of every sys.path entry"
    )


def urdf_path() -> pathlib.Path:
    """Path of the 29-DoF G1 URDF."""
    return description_dir() / "urdf" / URDF_NAME


def mesh_dir() -> pathlib.Path:
    """Folder of the G1 STL meshes."""
    return description_dir() / "meshes"


@functools.cache
def urdf_text() -> str:
    """The URDF as text (cached)."""
    return urdf_path().read_text()

"""Where qpik's shipped data lives: the repository in a checkout, ``qpik/_data`` in a wheel."""

from __future__ import annotations

import importlib.metadata
from pathlib import Path

from .errors import RobotLoadError

_PKG = Path(__file__).resolve().parent


def data_dir(kind: str) -> Path:
    """The folder of shipped ``robots``, ``tasks`` or ``viz`` files."""
    for candidate in (_PKG / "_data" / kind, _PKG.parent / kind):
        if candidate.is_dir():
            return candidate
    raise FileNotFoundError(f"qpik data folder {kind!r} is missing from the installation")


def example_robot_data_share() -> Path:
    """The ``share/example-robot-data`` folder of the installed example-robot-data wheel.

    The PyPI distribution has no Python module; its files lie under ``cmeel.prefix``.
    """
    try:
        dist = importlib.metadata.distribution("example-robot-data")
    except importlib.metadata.PackageNotFoundError:
        raise RobotLoadError(
            "this robot comes from example-robot-data, which is not installed: "
            "pip install example-robot-data"
        ) from None
    share = Path(str(dist.locate_file("cmeel.prefix/share/example-robot-data")))
    if not (share / "robots").is_dir():
        raise RobotLoadError(
            f"example-robot-data is installed but its robots folder is missing under {share}"
        )
    return share


def resolve_urdf(uri: str, base: Path) -> tuple[Path, list[str]]:
    """Resolve a manifest's ``urdf`` entry to a file and the package dirs for its meshes."""
    prefix = "package://example-robot-data/"
    if uri.startswith(prefix):
        share = example_robot_data_share()
        return share / uri[len(prefix):], [str(share.parent)]
    if uri.startswith("package://"):
        raise RobotLoadError(
            f"urdf {uri!r}: only package://example-robot-data/... URIs are resolved; "
            "give a path relative to the manifest otherwise"
        )
    path = (base / uri).resolve()
    return path, [str(path.parent)]

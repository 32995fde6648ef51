"""For the peers' workers, which run in other environments and import this file from
their own folder (never qpik): a URDF written to a temporary file without its visuals and
collisions, so that no mesh has to be resolved."""

import os
import tempfile
import xml.etree.ElementTree as ET
from collections.abc import Iterator
from contextlib import contextmanager


@contextmanager
def meshless_urdf(urdf: str) -> Iterator[str]:
    """The path of a temporary copy of ``urdf`` (its text) without meshes, removed after."""
    root = ET.fromstring(urdf)
    for link in root.findall("link"):
        for tag in ("visual", "collision"):
            for el in link.findall(tag):
                link.remove(el)
    with tempfile.NamedTemporaryFile("w", suffix=".urdf", delete=False) as f:
        f.write(ET.tostring(root, encoding="unicode"))
    try:
        yield f.name
    finally:
        os.unlink(f.name)

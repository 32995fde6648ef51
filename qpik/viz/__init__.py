"""Live visualisation in the browser with MeshCat (server owned by qpik, loopback only)."""

from .server import MeshcatServer as MeshcatServer
from .viewer import Viewer as Viewer

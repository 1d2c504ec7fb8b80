"""Users' CAD meshes as parts: repaired, framed where their task needs it, decomposed into convex
pieces (exact slices or CoACD's hulls), cached. What a part's task needs of it (its insertion
frame's rule, a measured bore, the outline) comes from the task (:class:`asmgrasp.tasks.PartNeeds`).
"""

from asmgrasp.cad.frame import auto_frame
from asmgrasp.cad.mesh import load_mesh_part
from asmgrasp.cad.settings import MeshSettings
from asmgrasp.parts.heights import clear_bore, mesh_heights

__all__ = ["MeshSettings", "auto_frame", "clear_bore", "load_mesh_part", "mesh_heights"]

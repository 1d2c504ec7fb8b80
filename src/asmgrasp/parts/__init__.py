"""Stage 1: procedural parts (brackets, gears, shapes) and their assembly fixtures."""

from asmgrasp.parts.boundary import TriMesh
from asmgrasp.parts.family import Draft, Family, generate_part
from asmgrasp.parts.files import load_part, write_part
from asmgrasp.parts.part import Part
from asmgrasp.parts.registry import FAMILIES, get_family
from asmgrasp.parts.solid import Prism

__all__ = ["FAMILIES", "Draft", "Family", "Part", "Prism", "TriMesh", "generate_part", "get_family", "load_part", "write_part"]

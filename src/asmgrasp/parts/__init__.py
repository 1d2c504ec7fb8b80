"""Stage 1: procedural parts (the registered families: brackets, gears, shapes) and their assembly fixtures."""

from asmgrasp.parts.boundary import TriMesh
from asmgrasp.parts.family import Draft, Family, generate_part
from asmgrasp.parts.files import load_part, write_part
from asmgrasp.parts.part import Part
from asmgrasp.parts.registry import FAMILIES, family_names_text, get_family, register_family, unregister_family
from asmgrasp.parts.solid import Prism

__all__ = [
    "FAMILIES",
    "Draft",
    "Family",
    "Part",
    "Prism",
    "TriMesh",
    "family_names_text",
    "generate_part",
    "get_family",
    "load_part",
    "register_family",
    "unregister_family",
    "write_part",
]

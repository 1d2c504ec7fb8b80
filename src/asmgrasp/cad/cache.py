"""The decomposition cache: parts made from meshes, keyed by the file's bytes and the settings,
under ``ASMGRASP_CACHE`` (default ``~/.cache/asmgrasp``); a damaged entry is built again."""

from __future__ import annotations

import contextlib
import hashlib
import io
import json
import os
import tempfile
from dataclasses import asdict
from pathlib import Path

import numpy as np

from asmgrasp.cad.settings import MeshSettings
from asmgrasp.io import write_atomic
from asmgrasp.parts.boundary import TriMesh
from asmgrasp.parts.files import part_from_json
from asmgrasp.parts.part import Part

#: Bumped whenever a cached part would come out differently.
CACHE_FORMAT = 8  # 5: slices merged up stacks of layers (MeshSettings.merge_layers); 6: their lofts inset less;
# 7: round bores in the fewest sides, gears' root arcs kept in the core, a bore measured at its narrowest (issue 40);
# 8: an outline's coves drawn with a corner fewer where that stays within the tolerance (sections.straighten_coves),
# a bore through several stacks in one sleeve of pieces (parts.sleeves), a round hole's centre its area's centroid


def cache_root(cache_dir: Path | str | None = None) -> Path:
    """Where decompositions are cached: ``cache_dir``, else ``$ASMGRASP_CACHE``, else ``~/.cache/asmgrasp``."""
    if cache_dir is not None:
        return Path(cache_dir)
    if os.environ.get("ASMGRASP_CACHE"):
        return Path(os.environ["ASMGRASP_CACHE"])
    try:
        return Path.home() / ".cache" / "asmgrasp"
    except RuntimeError:  # no home directory (a container user without a passwd entry)
        return Path(tempfile.gettempdir()) / "asmgrasp-cache"


def cache_key(data: bytes, suffix: str, settings: MeshSettings, name: str) -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        release = version("asmgrasp")
    except PackageNotFoundError:
        release = "unknown"
    digest = hashlib.sha256(data)
    recipe = {"settings": asdict(settings), "suffix": suffix, "name": name, "format": CACHE_FORMAT, "version": release}
    digest.update(json.dumps(recipe, sort_keys=True, default=str).encode())
    return digest.hexdigest()


def cached_part(key: str, cache_dir: Path | str | None) -> tuple[Part, list[str]] | None:
    path = cache_root(cache_dir) / "parts" / f"{key}.npz"
    if not path.is_file():
        return None
    try:
        with np.load(path) as npz:
            data = json.loads(bytes(npz["part"]).decode("utf-8"))
            report = list(json.loads(bytes(npz["report"]).decode("utf-8")))
            mesh = TriMesh(np.asarray(npz["vertices"], dtype=np.float64), np.asarray(npz["faces"], dtype=np.int64))
        part = part_from_json(data, mesh)
    except Exception:  # a damaged entry: build the part again (and rewrite it)
        return None
    return part, [*report, f"from the cache {path}"]


def store_part(key: str, part: Part, report: list[str], cache_dir: Path | str | None) -> None:
    buf = io.BytesIO()
    np.savez(
        buf,
        part=np.frombuffer(json.dumps(part.to_json()).encode("utf-8"), dtype=np.uint8),
        report=np.frombuffer(json.dumps(report).encode("utf-8"), dtype=np.uint8),
        vertices=part.mesh.vertices,
        faces=part.mesh.faces,
    )
    path = cache_root(cache_dir) / "parts" / f"{key}.npz"
    with contextlib.suppress(OSError):  # a read-only cache only costs time
        path.parent.mkdir(parents=True, exist_ok=True)
        write_atomic(path, buf.getvalue())

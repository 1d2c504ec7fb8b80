"""CoACD, time-bounded: its approximate convex decomposition (Wei et al., SIGGRAPH 2022) of a copy
simplified to at most :data:`COACD_FACES` faces, run in a child process
(:mod:`asmgrasp.cad.coacd_worker`) that is stopped at its budget, its hulls cached per mesh."""

from __future__ import annotations

import hashlib
import io
import json
import math
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from asmgrasp.cad.cache import cache_root
from asmgrasp.cad.distance import surface_distance
from asmgrasp.errors import GeometryError, InputError
from asmgrasp.io import write_atomic
from asmgrasp.parts.solid import Hull

#: CoACD runs on a copy of the mesh with at most this many faces.
COACD_FACES = 4000
#: The farthest (m) the simplified copy may lie from the mesh (either way), else CoACD is not run.
COACD_DEVIATION = 2e-4


def coacd_hulls(
    mesh: Any, concavity: float, budget: float, cache_dir: Path | str | None, progress: bool
) -> tuple[list[Hull], str]:
    """CoACD's hulls of the mesh (part frame), decomposed from a copy with at most
    :data:`COACD_FACES` faces in a child process stopped after ``budget`` seconds (``concavity``:
    CoACD's threshold); from the cache when the same mesh was decomposed with the same settings."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        release = version("coacd")
    except PackageNotFoundError:
        release = "unknown"
    concavity = float(concavity)
    recipe = {"threshold": concavity, "seed": 0, "version": release, "faces": COACD_FACES}
    digest = hashlib.sha256()
    digest.update(np.ascontiguousarray(mesh.vertices, dtype="<f8").tobytes())
    digest.update(np.ascontiguousarray(mesh.faces, dtype="<i8").tobytes())
    digest.update(json.dumps(recipe, sort_keys=True).encode())
    path = cache_root(cache_dir) / "coacd" / f"{digest.hexdigest()}.npz"
    damaged = ""
    if path.exists():
        try:
            with np.load(path) as npz:
                cached = [Hull(npz[k]) for k in sorted(npz.files)]
            if cached:
                return cached, f"CoACD (threshold {concavity:g}): from the cache {path}"
            damaged = " (the cached entry was empty: decomposed again)"
        except Exception:  # any damage (a truncated zip, bad arrays): decompose again and rewrite
            damaged = " (the cached entry was damaged: decomposed again)"
    copy, simplified = _simplified(mesh)
    found = _run_coacd(copy, concavity, float(budget), progress)
    hulls = []
    for verts in found:
        try:
            hulls.append(Hull(np.asarray(verts, dtype=np.float64)))
        except GeometryError:
            continue  # a sliver with no volume
    if not hulls:
        raise InputError("CoACD found no convex piece with a volume in the mesh")
    buf = io.BytesIO()
    arrays: dict[str, Any] = {f"h{k:04d}": h.points for k, h in enumerate(hulls)}
    np.savez(buf, **arrays)
    note = f"CoACD (threshold {concavity:g}) on {simplified}: {len(hulls)} hulls"
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        write_atomic(path, buf.getvalue())
        note += f", cached in {path}{damaged}"
    except OSError as exc:
        note += f" (not cached: {exc.strerror or exc}){damaged}"
    return hulls, note


def _simplified(mesh: Any) -> tuple[Any, str]:
    """The mesh, or a copy simplified to :data:`COACD_FACES` faces (quadric edge collapse) when it
    has more; and words for which. Refused when the copy strays more than :data:`COACD_DEVIATION`."""
    import trimesh

    if len(mesh.faces) <= COACD_FACES:
        return mesh, f"the mesh ({len(mesh.faces)} faces)"
    import fast_simplification

    points, faces = fast_simplification.simplify(
        np.asarray(mesh.vertices, dtype=np.float64), np.asarray(mesh.faces, dtype=np.int64), target_count=COACD_FACES
    )
    copy = trimesh.Trimesh(points, faces, process=True)
    apart = max(surface_distance(mesh.vertices, copy), surface_distance(copy.vertices, mesh))
    if apart > COACD_DEVIATION:
        raise InputError(
            f"simplified to {len(copy.faces)} faces for CoACD, the mesh moves by up to {apart * 1e3:.3f} mm; expected at most "
            f"{COACD_DEVIATION * 1e3:g} mm"
        )
    return copy, f"a copy simplified from {len(mesh.faces)} to {len(copy.faces)} faces (within {apart * 1e3:.3f} mm)"


def _run_coacd(mesh: Any, concavity: float, budget: float, progress: bool) -> list[np.ndarray]:
    """CoACD's hulls' vertices, computed in a child process that is stopped after ``budget`` seconds."""
    from tqdm import tqdm

    with tempfile.TemporaryDirectory(prefix="asmgrasp_coacd_") as tmp:
        src, dst = Path(tmp) / "mesh.npz", Path(tmp) / "hulls.npz"
        np.savez(src, vertices=np.asarray(mesh.vertices, dtype=np.float64), faces=np.asarray(mesh.faces, dtype=np.int64))
        cmd = [sys.executable, "-m", "asmgrasp.cad.coacd_worker", str(src), str(dst), repr(concavity)]
        t0 = time.monotonic()
        proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        bar = tqdm(
            total=math.ceil(budget),
            desc=f"CoACD on {len(mesh.faces)} faces",
            unit="s",
            bar_format="{desc}: {n}/{total} s of its budget",
            disable=not progress,
            file=sys.stderr,
        )
        try:
            while proc.poll() is None:
                elapsed = time.monotonic() - t0
                if elapsed > budget:
                    proc.kill()
                    proc.wait()
                    raise InputError(
                        f"CoACD did not finish within its budget of {budget:g} s on {len(mesh.faces)} faces; "
                        "expected it to: raise --coacd-budget or use --decompose slice"
                    )
                if int(elapsed) > bar.n:  # one redraw a second
                    bar.update(min(int(elapsed), bar.total) - bar.n)
                time.sleep(0.1)
        finally:
            bar.close()
            if proc.poll() is None:
                proc.kill()
                proc.wait()
        errors = proc.stderr.read().decode(errors="replace").strip() if proc.stderr else ""
        if proc.returncode != 0 or not dst.exists():
            last = errors.splitlines()[-1] if errors else f"exit status {proc.returncode}"
            raise InputError(f"CoACD failed on the mesh: {last}")
        with np.load(dst) as npz:
            return [npz[k] for k in sorted(npz.files)]

"""A locate request as a user makes one: the files (a depth image, a camera, a mesh, a region of
interest or a mask), read and checked once, then located; and the picture of the answer.

The command line (``asmgrasp locate``), the Python API (``api.locate``) and the service go through
:func:`locate_files`.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from asmgrasp.errors import InputError
from asmgrasp.perception.check import visible_model
from asmgrasp.perception.files import CameraFile, check_depth, parse_roi, read_camera, read_depth, read_mask
from asmgrasp.perception.locate import LocateConfig, Located, MeshModel, locate, mesh_model
from asmgrasp.types import PinholeCamera

#: The units a mesh file may be in (its coordinates times this are metres).
MESH_UNITS = {"m": 1.0, "mm": 0.001, "cm": 0.01, "in": 0.0254}


@dataclass(frozen=True, eq=False)
class Scene:
    """What a locate request reads: the depth image (m), its camera, the mesh (metres, its file's
    own axes) and the region the part may be in (None: anywhere above the table)."""

    depth: NDArray[np.float32]
    camera: PinholeCamera
    mesh: Any
    region: NDArray[np.bool_] | None
    sources: dict[str, str]


def read_mesh_file(path: str | Path, units: str = "m") -> Any:
    """The mesh at ``path`` as ``parts import`` reads it (STL, OBJ, PLY, ...; size and face count
    bounded, every coordinate finite), its coordinates scaled to metres by ``units``, not moved."""
    from asmgrasp.cad.load import check_size, read_mesh, read_mesh_bytes
    from asmgrasp.cad.settings import MAX_FACES

    if units not in MESH_UNITS:
        raise InputError(f"--units must be one of {', '.join(MESH_UNITS)}, got {units!r}")
    p = Path(path)
    mesh = read_mesh(read_mesh_bytes(p), p, MAX_FACES)
    mesh.apply_scale(MESH_UNITS[units])
    check_size(mesh, p, units)
    return mesh


def _inline(camera: object) -> bool:
    """Whether ``camera`` is the intrinsics typed inline (numbers and commas), not a file."""
    text = str(camera)
    return "," in text and all(
        part.strip().replace(".", "", 1).replace("-", "", 1).replace("e", "", 1).isdigit() for part in text.split(",")
    )


def read_scene(
    depth: str | Path | NDArray[Any],
    camera: str | Path | PinholeCamera | None,
    mesh: str | Path | Any,
    units: str = "m",
    roi: str | None = None,
    mask: str | Path | NDArray[Any] | None = None,
    depth_scale: float | None = None,
    topic: str | None = None,
) -> Scene:
    """The request's files read and checked (each refusal one line naming the value): ``camera``
    may be None where a bag's CameraInfo gives it."""
    if roi is not None and mask is not None:
        raise InputError("give a region of interest (--roi) or a mask (--mask), not both")
    sources: dict[str, str] = {}
    cam_file: CameraFile | None = None
    if isinstance(camera, PinholeCamera):
        cam_file = CameraFile(camera, None, "given")
    elif camera is not None:
        size = None
        if isinstance(depth, np.ndarray) and depth.ndim == 2:
            size = (int(depth.shape[1]), int(depth.shape[0]))
        elif _inline(camera):  # fx,fy,cx,cy: the image's size is the depth file's
            first = read_depth(Path(str(depth)), depth_scale=depth_scale, topic=topic)
            size = (int(first.depth.shape[1]), int(first.depth.shape[0]))
        cam_file = read_camera(camera, image_size=size)
    if isinstance(depth, np.ndarray):
        if not np.issubdtype(depth.dtype, np.floating):  # a 16-bit PNG's counts are not metres
            raise InputError(
                f"a depth array must be floats in metres, got {depth.dtype}: a sensor's integer image is counts; "
                "give its file (with its depth scale), or divide by the scale"
            )
        image = check_depth(np.asarray(depth, dtype=np.float32), cam_file)
        sources["depth"] = "an array (m)"
        cam = cam_file.camera if cam_file is not None else None
    else:
        read = read_depth(depth, camera=cam_file, depth_scale=depth_scale, topic=topic)
        image = check_depth(read, cam_file)
        sources["depth"] = read.source
        cam = cam_file.camera if cam_file is not None else read.camera
    if cam is None:
        raise InputError(
            "no camera: give --camera (camera.json, a CameraInfo YAML or fx,fy,cx,cy) or a bag with a CameraInfo topic"
        )
    if cam_file is not None:
        sources["camera"] = cam_file.source
    shape = (cam.height, cam.width)
    region = None
    if roi is not None:
        x, y, w, h = parse_roi(roi, shape)
        region = np.zeros(shape, dtype=bool)
        region[y : y + h, x : x + w] = True
    elif isinstance(mask, np.ndarray):
        if mask.shape != shape:
            raise InputError(f"the mask is {mask.shape[1]} x {mask.shape[0]} pixels, the camera's {cam.width} x {cam.height}")
        region = np.asarray(mask, dtype=bool)
        if not region.any():
            raise InputError("the mask is empty: no pixel marks the part")
    elif mask is not None:
        region = read_mask(mask, shape)
    if region is not None and not (region & (image > 0)).any():
        what = (
            f"the ROI {roi!r}" if roi is not None else f"the mask {str(mask)!r}" if isinstance(mask, (str, Path)) else "the mask"
        )
        raise InputError(
            f"{what} holds no depth measurement (its pixels are 0, NaN or inf in the depth image); "
            "expected the part's pixels inside it"
        )
    part = read_mesh_file(mesh, units) if isinstance(mesh, (str, Path)) else mesh
    return Scene(image, cam, part, region, sources)


class LocateConfigTypeError(InputError, TypeError):
    """A locate request's ``config`` that is not a :class:`LocateConfig` (a ``TypeError`` and an ``InputError``)."""


def locate_scene(scene: Scene, cfg: LocateConfig | None = None, model: MeshModel | None = None) -> Located:
    """:func:`asmgrasp.perception.locate.locate` on a read scene; ``cfg`` a :class:`LocateConfig` (or None)."""
    if cfg is not None and not isinstance(cfg, LocateConfig):
        raise LocateConfigTypeError(f"config must be a LocateConfig (perception.model) or None, got {type(cfg).__name__}")
    return locate(scene.depth, scene.camera, scene.mesh, scene.region, cfg, model=model or mesh_model(scene.mesh, cfg))


def picture(scene: Scene, found: Located, out: Path, model: MeshModel | None = None) -> Path:
    """The depth image with the located mesh drawn over it (its visible surface, green when
    trusted, red when refused) and the check's verdict."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from asmgrasp.io import save_figure

    fig, ax = plt.subplots(figsize=(8, 6.4))
    depth = np.where(scene.depth > 0, scene.depth, np.nan)
    shown = ax.imshow(depth, cmap="gray_r")
    fig.colorbar(shown, ax=ax, label="depth (m)", shrink=0.8)
    if scene.region is not None:
        ax.contour(scene.region.astype(float), levels=[0.5], colors="tab:blue", linewidths=1)
    if found.pose is not None:
        model = model or mesh_model(scene.mesh)
        _, v, u = visible_model(found.pose, scene.camera, model, step=1)
        ax.scatter(u, v, s=0.3, c="tab:green" if found.trusted else "tab:red", alpha=0.5, linewidths=0)
    verdict = "trusted" if found.trusted else f"refused: {found.reason}"
    ax.set_title(f"located: {verdict}"[:110], fontsize=9)
    ax.set_xlabel("u (px)")
    ax.set_ylabel("v (px)")
    return save_figure(fig, out)

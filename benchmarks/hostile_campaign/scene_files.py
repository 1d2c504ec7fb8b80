"""The second campaign's files as values (builders): the peg and its fixture (tests/task_meshes.py's
chamfered peg in a blind hole, mm), and a camera's view of a box on the table (a depth image as
.npy, .npz and 16-bit PNG, its camera as BOP camera.json and ROS CameraInfo YAML, its pose, a
mask and a ROS 2 bag), made once in a temporary directory; :func:`scene_file` gives one of them,
damaged as a case asks."""

from __future__ import annotations

import functools
import io
import json
import sys
import tempfile
from pathlib import Path
from typing import Any

from .builders import builder
from .paths import ROOT


@functools.cache
def _peg_dir() -> Path:
    sys.path.insert(0, str(ROOT))
    from tests.task_meshes import peg_in_hole

    d = Path(tempfile.mkdtemp(prefix="asmgrasp_hostile_peg_"))
    a = peg_in_hole(d, 0.2)
    (d / "part.stl").write_bytes(a.part.read_bytes())
    (d / "fixture.stl").write_bytes(a.fixture.read_bytes())
    return d


@builder("peg_part")
def peg_part() -> bytes:
    """The peg (a shape, 10 mm across, 30 mm long), STL in mm."""
    return (_peg_dir() / "part.stl").read_bytes()


@builder("peg_fixture")
def peg_fixture() -> bytes:
    """The peg's fixture (a 40 x 40 x 20 mm block with a chamfered blind hole), STL in mm."""
    return (_peg_dir() / "fixture.stl").read_bytes()


def write_scene(out: Path) -> None:
    """The camera's view of a 50 x 30 x 20 mm box into ``out``."""
    import numpy as np
    import trimesh
    from PIL import Image

    from asmgrasp.sim.camera_scene import DEFAULT_CAMERA, CameraScene
    from asmgrasp.sim.placement import look_at
    from asmgrasp.sim.sensors import Calibration
    from asmgrasp.types import Pose

    out.mkdir(parents=True, exist_ok=True)
    box = trimesh.creation.box((0.05, 0.03, 0.02))
    box.apply_translation([0.0, 0.0, 0.01])
    box.export(out / "box.stl")
    scene = CameraScene(box, Pose.planar(0.02, -0.01, 0.6))
    cam_pose = look_at(np.array([0.12, -0.08, 0.42]), np.array([0.02, -0.01, 0.0]), 0.4)
    image = scene.render(DEFAULT_CAMERA, cam_pose, "ideal", rng=5, calibration=Calibration())
    depth = image.depth.astype(np.float32)
    np.save(out / "depth.npy", depth)
    np.savez(out / "depth.npz", depth=depth)
    mm = np.round(depth * 1000).astype(np.uint16)
    Image.fromarray(mm).save(out / "depth.png")
    c = DEFAULT_CAMERA
    (out / "camera.json").write_text(
        json.dumps({"fx": c.fx, "fy": c.fy, "cx": c.cx, "cy": c.cy, "width": c.width, "height": c.height, "depth_scale": 1.0})
    )
    k = [c.fx, 0.0, c.cx, 0.0, c.fy, c.cy, 0.0, 0.0, 1.0]
    p = [c.fx, 0.0, c.cx, 0.0, 0.0, c.fy, c.cy, 0.0, 0.0, 0.0, 1.0, 0.0]
    (out / "camera.yaml").write_text(
        f"image_width: {c.width}\nimage_height: {c.height}\ncamera_name: depth\n"
        f"camera_matrix:\n  rows: 3\n  cols: 3\n  data: {k}\n"
        "distortion_model: plumb_bob\ndistortion_coefficients:\n  rows: 1\n  cols: 5\n  data: [0.0, 0.0, 0.0, 0.0, 0.0]\n"
        "rectification_matrix:\n  rows: 3\n  cols: 3\n  data: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]\n"
        f"projection_matrix:\n  rows: 3\n  cols: 4\n  data: {p}\n"
    )
    from scipy.spatial.transform import Rotation

    q = Rotation.from_matrix(cam_pose.rotation_matrix()).as_quat()
    (out / "camera_pose.txt").write_text(",".join(f"{v:.9f}" for v in [*cam_pose.position, *q]))
    (out / "camera_pose.json").write_text(json.dumps(cam_pose.matrix().tolist()))
    mask = image.ids == 0
    np.save(out / "mask.npy", mask)
    Image.fromarray((mask * 255).astype(np.uint8)).save(out / "mask.png")
    _bag(out / "bag", mm, k)


def _bag(path: Path, mm: Any, k: list[float]) -> None:
    import numpy as np
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_HUMBLE)
    t = ts.types
    h, w = mm.shape

    def head(sec: int) -> Any:
        return t["std_msgs/msg/Header"](stamp=t["builtin_interfaces/msg/Time"](sec=sec, nanosec=0), frame_id="cam")

    roi = t["sensor_msgs/msg/RegionOfInterest"](x_offset=0, y_offset=0, height=0, width=0, do_rectify=False)
    info = t["sensor_msgs/msg/CameraInfo"](
        header=head(100), height=h, width=w, distortion_model="plumb_bob", binning_x=0, binning_y=0, roi=roi,
        k=np.array(k, float), d=np.zeros(5), r=np.eye(3).ravel(), p=np.zeros(12),
    )  # fmt: skip
    img = t["sensor_msgs/msg/Image"](
        header=head(100), height=h, width=w, encoding="16UC1", is_bigendian=0, step=w * 2,
        data=mm.astype("<u2").view(np.uint8).reshape(-1),
    )  # fmt: skip
    with Writer(path, version=9, storage_plugin=StoragePlugin.SQLITE3) as wr:
        for i, (topic, msg) in enumerate((("/cam/info", info), ("/cam/depth", img))):
            conn = wr.add_connection(topic, msg.__msgtype__, typestore=ts)
            wr.write(conn, 100 * 10**9 + i * 10**6, ts.serialize_cdr(msg, msg.__msgtype__))


@functools.cache
def _scene_dir() -> Path:
    d = Path(tempfile.mkdtemp(prefix="asmgrasp_hostile_scene_"))
    write_scene(d)
    return d


def _npy(a: Any) -> bytes:
    import numpy as np

    buf = io.BytesIO()
    np.save(buf, a)
    return buf.getvalue()


@builder("scene_file")
def scene_file(name: str, damage: str | None = None) -> bytes:
    """One of the scene's files (``depth.npy``, ``depth.png``, ``camera.json``, ``box.stl``, ``mask.png``,
    ``bag.db3``, ...), or ``damage``d: ``nan`` (a third of the depth NaN), ``negative`` (depth times -1),
    ``inf``, ``zeros``, ``huge`` (depth times 1e6), ``int64``, ``3d`` (an extra axis), ``tiny`` (2 x 2),
    ``transposed``, ``object`` (a pickled object array), ``complex``, ``bool``, ``rgb`` (an 8-bit RGB PNG),
    ``png16_zero``, ``half`` (the first half of the bytes)."""
    import numpy as np
    from PIL import Image

    d = _scene_dir()
    path = d / "bag" / "bag.db3" if name == "bag.db3" else d / name
    data = path.read_bytes()
    if damage is None:
        return data
    if damage == "half":
        return data[: len(data) // 2]
    depth = np.load(d / "depth.npy")
    made: dict[str, Any] = {
        "nan": lambda: np.where(np.arange(depth.size).reshape(depth.shape) % 3 == 0, np.nan, depth).astype(np.float32),
        "negative": lambda: -depth,
        "inf": lambda: np.full_like(depth, np.inf),
        "zeros": lambda: np.zeros_like(depth),
        "huge": lambda: depth * 1e6,
        "int64": lambda: (depth * 1000).astype(np.int64),
        "3d": lambda: depth[None, :, :],
        "tiny": lambda: depth[:2, :2],
        "transposed": lambda: depth.T.copy(),
        "complex": lambda: depth.astype(np.complex64),
        "bool": lambda: depth > 0,
        "empty": lambda: np.zeros((0, 0), np.float32),
        "strings": lambda: np.array([["a", "b"], ["c", "d"]]),
    }
    if damage == "object":
        buf = io.BytesIO()
        np.save(buf, np.array([{"a": 1}, None], dtype=object), allow_pickle=True)
        return buf.getvalue()
    if damage == "rgb":
        buf = io.BytesIO()
        Image.new("RGB", (640, 480), (10, 20, 30)).save(buf, format="PNG")
        return buf.getvalue()
    if damage == "png16_zero":
        buf = io.BytesIO()
        Image.fromarray(np.zeros((480, 640), np.uint16)).save(buf, format="PNG")
        return buf.getvalue()
    if damage == "png_small":
        buf = io.BytesIO()
        Image.fromarray(np.round(depth[:100, :100] * 1000).astype(np.uint16)).save(buf, format="PNG")
        return buf.getvalue()
    if damage.startswith("npz_"):
        buf = io.BytesIO()
        key = damage[4:]
        if key == "two":
            np.savez(buf, a=depth, b=depth)
        elif key == "none":
            np.savez(buf)
        else:
            np.savez(buf, **{key: depth})
        return buf.getvalue()
    return _npy(made[damage]())

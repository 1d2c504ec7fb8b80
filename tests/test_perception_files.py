"""The readers of a real camera's files (perception/files.py): each format written here the way its
tools write it (BOP's JSON, ROS's CameraInfo YAML, 16-bit PNGs, NumPy arrays, ROS bags written by
rosbags in sqlite3 and MCAP storage, bare MCAP, ROS 1) and read back exactly; every damaged input
refused in one line naming the value."""

from __future__ import annotations

import json
import shutil
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from PIL import Image

from asmgrasp.errors import InputError
from asmgrasp.perception import files
from asmgrasp.perception.files import (
    CameraFile,
    DepthFile,
    check_depth,
    parse_roi,
    read_camera,
    read_depth,
    read_mask,
)
from asmgrasp.types import PinholeCamera

W, H = 64, 48
K = [600.5, 0.0, 31.25, 0.0, 601.0, 23.75, 0.0, 0.0, 1.0]


def refused(match: str, fn: Any, *args: Any, **kwargs: Any) -> str:
    """The one-line InputError ``fn(*args)`` raises, its text matching ``match``."""
    with pytest.raises(InputError, match=match) as info:
        fn(*args, **kwargs)
    text = str(info.value)
    assert "\n" not in text and len(text) < 400, text
    return text


def depth_mm(seed: int = 0) -> np.ndarray:
    """A table at 0.8 m with a part on it, in whole mm, some pixels without measurement."""
    rng = np.random.default_rng(seed)
    d = np.full((H, W), 800, np.uint16)
    d[10:30, 20:40] = 740
    d += rng.integers(0, 5, size=(H, W)).astype(np.uint16)
    d[0, :5] = 0
    return d


def write_json(path: Path, value: Any) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(value, indent=2))
    return path


def same_camera(camera: PinholeCamera, k: list[float] = K, size: tuple[int, int] = (W, H)) -> None:
    np.testing.assert_array_equal(camera.matrix.ravel(), k)
    assert (camera.width, camera.height) == size


# --- cameras ------------------------------------------------------------------------------------


def test_bop_camera_json_with_fx_keys(tmp_path: Path) -> None:
    p = write_json(
        tmp_path / "camera.json",
        {"cx": 31.25, "cy": 23.75, "depth_scale": 0.1, "fx": 600.5, "fy": 601.0, "height": H, "width": W},
    )
    cam = read_camera(p)
    assert isinstance(cam, CameraFile)
    same_camera(cam.camera)
    assert cam.depth_scale == pytest.approx(1e-4)  # 0.1 mm per unit
    assert cam.camera.distortion == ()
    assert "BOP" in cam.source


def test_bop_camera_json_with_cam_k(tmp_path: Path) -> None:
    cam = read_camera(write_json(tmp_path / "camera.json", {"cam_K": K, "depth_scale": 1.0, "width": W, "height": H}))
    same_camera(cam.camera)
    assert cam.depth_scale == pytest.approx(1e-3)
    cam = read_camera(str(write_json(tmp_path / "c2.json", {"cam_K": K, "width": W, "height": H})))
    assert cam.depth_scale is None


def scene_camera(path: Path, n: int = 3, vary: bool = True) -> Path:
    tree = {}
    for i in range(n):
        k = list(K)
        if vary:
            k[0] += i
        tree[str(i)] = {"cam_K": k, "depth_scale": 0.1, "cam_R_w2c": np.eye(3).ravel().tolist(), "cam_t_w2c": [0, 0, 500]}
    return write_json(path, tree)


def test_bop_scene_camera_json_chooses_an_image(tmp_path: Path) -> None:
    p = scene_camera(tmp_path / "scene_camera.json")
    cam = read_camera(f"{p}#2", image_size=(W, H))
    assert cam.camera.fx == K[0] + 2
    assert cam.depth_scale == pytest.approx(1e-4)
    assert "#2" in cam.source
    assert read_camera(f"{p}#000001", image_size=(W, H)).camera.fx == K[0] + 1  # BOP's zero-padded image names
    text = refused(r"3 images of different cameras: 0, 1, 2; expected one chosen as .*#ID", read_camera, p, (W, H))
    assert "scene_camera.json" in text
    refused(r"no image 7 in .*; its images: 0, 1, 2", read_camera, f"{p}#7", (W, H))
    refused(r"names no image after '#'", read_camera, f"{p}#", (W, H))


def test_bop_scene_camera_json_of_one_camera(tmp_path: Path) -> None:
    one = scene_camera(tmp_path / "a" / "scene_camera.json", n=1)
    same_camera(read_camera(one, image_size=(W, H)).camera)
    shared = scene_camera(tmp_path / "b" / "scene_camera.json", n=4, vary=False)
    cam = read_camera(shared, image_size=(W, H))
    same_camera(cam.camera)
    assert "4 images share" in cam.source
    refused(r"scene_camera.json gives no image size; expected the depth image's size", read_camera, shared)


def test_bop_scene_camera_takes_its_size_from_the_datasets_camera_json(tmp_path: Path) -> None:
    write_json(tmp_path / "lm" / "camera.json", {"cx": 1, "cy": 1, "fx": 1, "fy": 1, "depth_scale": 1.0, "width": W, "height": H})
    p = scene_camera(tmp_path / "lm" / "test" / "000002" / "scene_camera.json")
    cam = read_camera(f"{p}#0")
    same_camera(cam.camera)
    assert "camera.json" in cam.source


CALIBRATION_YAML = """image_width: {w}
image_height: {h}
camera_name: narrow_stereo
camera_matrix:
  rows: 3
  cols: 3
  data: [{k}]
distortion_model: plumb_bob
distortion_coefficients:
  rows: 1
  cols: 5
  data: [-0.1, 0.02, 0.001, -0.002, 0.003]
rectification_matrix:
  rows: 3
  cols: 3
  data: [1, 0, 0, 0, 1, 0, 0, 0, 1]
projection_matrix:
  rows: 3
  cols: 4
  data: [600.5, 0, 31.25, 0, 0, 601, 23.75, 0, 0, 0, 1, 0]
"""


def test_ros_camera_calibration_yaml(tmp_path: Path) -> None:
    p = tmp_path / "camera.yaml"
    p.write_text(CALIBRATION_YAML.format(w=W, h=H, k=", ".join(map(str, K))))
    cam = read_camera(p)
    same_camera(cam.camera)
    assert cam.camera.distortion == (-0.1, 0.02, 0.001, -0.002, 0.003)
    assert cam.depth_scale is None


def echoed_info(lower: bool, model: str = "plumb_bob", d: list[float] | None = None, k: list[float] = K) -> str:
    """A CameraInfo as ``ros2 topic echo --once`` (lower case) or ``rostopic echo -n 1`` (upper) prints it."""
    d = [0.05, -0.01, 0.0, 0.0, 0.0] if d is None else d
    kk, dd = ("k", "d") if lower else ("K", "D")
    lines = ["header:", "  stamp:", "    sec: 12", "    nanosec: 5", "  frame_id: camera_depth_optical_frame"]
    lines += [f"height: {H}", f"width: {W}", f"distortion_model: {model}", f"{dd}:"] + [f"- {v}" for v in d]
    lines += [f"{kk}:"] + [f"- {v}" for v in k]
    lines += ["r:"] + [f"- {v}" for v in np.eye(3).ravel()] + ["binning_x: 0", "binning_y: 0"]
    lines += ["roi:", "  x_offset: 0", "  y_offset: 0", "  height: 0", "  width: 0", "  do_rectify: false", "---", ""]
    return "\n".join(lines)


def test_dumped_camera_info_yaml_ros2_and_ros1(tmp_path: Path) -> None:
    p = tmp_path / "info.yaml"
    p.write_text(echoed_info(lower=True))
    cam = read_camera(p)
    same_camera(cam.camera)
    assert cam.camera.distortion == (0.05, -0.01, 0.0, 0.0, 0.0)
    rational = [0.1, -0.2, 0.001, 0.002, 0.01, 0.3, -0.1, 0.05]
    p.write_text(echoed_info(lower=False, model="rational_polynomial", d=rational))
    cam = read_camera(p)
    same_camera(cam.camera)
    assert cam.camera.distortion == tuple(rational)
    p.write_text(echoed_info(lower=True, model="rational_polynomial", d=[*rational, 0, 0, 0, 0, 0, 0]))  # 14, zeros past 8
    assert read_camera(p).camera.distortion == tuple(rational)
    p.write_text(echoed_info(lower=True, model="none", d=[]))
    assert read_camera(p).camera.distortion == ()


def test_camera_info_binning_and_roi(tmp_path: Path) -> None:
    info = {"width": 640, "height": 480, "k": [600, 0, 320, 0, 600, 240, 0, 0, 1], "d": [], "distortion_model": "plumb_bob"}
    cam = files.camera_of_info({**info, "binning_x": 2, "binning_y": 2}, "info")
    assert (cam.fx, cam.fy, cam.cx, cam.cy, cam.width, cam.height) == (300, 300, 160, 120, 320, 240)
    roi = {"x_offset": 100, "y_offset": 40, "width": 200, "height": 100, "do_rectify": False}
    cam = files.camera_of_info({**info, "roi": roi}, "info")
    assert (cam.cx, cam.cy, cam.width, cam.height) == (220, 200, 200, 100)
    refused(
        r"roi 500,40,200,100 .* is not inside its 640x480 image",
        files.camera_of_info,
        {**info, "roi": {**roi, "x_offset": 500}},
        "info",
    )


def test_fisheye_and_unknown_distortion_models_refused(tmp_path: Path) -> None:
    p = tmp_path / "info.yaml"
    for model in ("equidistant", "fisheye"):
        p.write_text(echoed_info(lower=True, model=model, d=[0.1, 0.01, 0.0, 0.0]))
        refused(
            rf"distortion model '{model}' \(fisheye\) is not read; expected plumb_bob, rational_polynomial or none",
            read_camera,
            p,
        )
    p.write_text(echoed_info(lower=True, model="kb8"))
    refused(r"unknown distortion model 'kb8'", read_camera, p)
    p.write_text(echoed_info(lower=True, d=[0.1, 0.2]))
    refused(r"plumb_bob takes 5 coefficients, got 2", read_camera, p)
    p.write_text(echoed_info(lower=True, d=[1e9, 1e9, 0.0, 0.0, 0.0]))  # no lens: every pixel would undistort to NaN
    refused(r"camera distortion \[1000000000.0, .*cannot be undone over the .* image: pixel \(0, 0\)", read_camera, p)
    real = PinholeCamera(600.0, 600.0, 320.0, 240.0, 640, 480, (-0.28, 0.09, 0.001, -0.0005, -0.015))  # a wide lens
    assert np.allclose(real.project(real.rays([0.0, 639.0], [0.0, 479.0])), [[0.0, 0.0], [639.0, 479.0]], atol=0.01)


def test_inline_camera() -> None:
    cam = read_camera("600.5,601,31.25,23.75", image_size=(W, H))
    same_camera(cam.camera)
    assert cam.depth_scale is None and cam.source == "fx,fy,cx,cy inline"
    same_camera(read_camera(f" 600.5, 601, 31.25, 23.75, {W}, {H} ").camera)
    refused(r"gives fx,fy,cx,cy but no image size", read_camera, "600,600,32,24")
    refused(r"the camera '6e0e,600,32,24' must be fx,fy,cx,cy in pixels", read_camera, "6e0e,600,32,24", (W, H))
    refused(r"has 5 numbers; expected fx,fy,cx,cy or fx,fy,cx,cy,width,height", read_camera, "600,600,32,24,64", (W, H))
    refused(r"must be a whole number of pixels", read_camera, "600,600,32,24", (64.5, 48))
    refused(r"focal lengths must be positive pixels, got fx=0, fy=600", read_camera, "0,600,32,24", (W, H))
    refused(r"focal lengths must be positive pixels, got fx=-600", read_camera, "-600,600,32,24", (W, H))
    refused(
        r"principal point \(320, 240\) lies far outside its 64x48 image: is K for another resolution",
        read_camera,
        "600,600,320,240",
        (W, H),
    )


def test_a_k_that_is_not_a_camera_is_refused(tmp_path: Path) -> None:
    def bop(k: list[float]) -> Path:
        return write_json(tmp_path / "camera.json", {"cam_K": k, "width": W, "height": H})

    refused(r"K is all zeros: the camera is not calibrated", read_camera, bop([0.0] * 9))
    refused(r"is written column-major", read_camera, bop([600.5, 0, 0, 0, 601, 0, 31.25, 23.75, 1]))
    refused(r"K's last row must be 0, 0, 1", read_camera, bop([*K[:8], 2.0]))
    refused(r"cam_K must be 9 numbers, got 4", read_camera, bop(K[:4]))
    refused(r"cam_K must be a number, got the text 'x'", read_camera, bop(["x", *K[1:]]))
    refused(r"K has skew 3", read_camera, bop([600.5, 3.0, *K[2:]]))
    p = write_json(tmp_path / "camera.json", {"cam_K": K, "width": 0, "height": H})
    refused(r"width must be a whole number of pixels in \[1, 20000\], got 0", read_camera, p)


def test_camera_files_that_are_not_cameras(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    refused(r"camera file '.*nope.json' is missing", read_camera, tmp_path / "nope.json")
    refused(r"is a directory; expected a file", read_camera, tmp_path)
    p = tmp_path / "bad.json"
    p.write_text("{ cam_K: ")
    refused(r"is not valid JSON", read_camera, p)
    p = tmp_path / "bad.yaml"
    p.write_text("k: [1, 2\nwidth: {")
    refused(r"is not valid YAML", read_camera, p)
    p.write_text("")
    refused(r"is empty", read_camera, p)
    p.write_text("%YAML:1.0\n---\ncamera_matrix: !!opencv-matrix\n  rows: 3\n")
    refused(r"OpenCV's FileStorage YAML", read_camera, p)
    p.write_text("- 1\n- 2\n")
    refused(r"holds a list of 2; expected a mapping", read_camera, p)
    p.write_text("fov: 60\nname: cam\n")
    refused(r"is neither BOP's camera.json .* its keys: fov, name", read_camera, p)
    p = write_json(tmp_path / "camera.json", {"cam_K": K, "width": W, "height": H})
    refused(r"holds one camera; '#3' chooses an image of a BOP scene_camera.json", read_camera, f"{p}#3")
    monkeypatch.setattr(files, "MAX_CAMERA_BYTES", 10)
    refused(r"camera file .* is 0 MB; expected at most 0 MB", read_camera, p)


# --- depth images -------------------------------------------------------------------------------


def write_png(path: Path, array: np.ndarray, mode: str | None = None) -> Path:
    img = Image.fromarray(array) if mode is None else Image.fromarray(array).convert(mode)
    img.save(path)
    return path


def test_16_bit_png_and_its_depth_scale(tmp_path: Path) -> None:
    raw = depth_mm()
    p = write_png(tmp_path / "000000.png", raw)
    assert Image.open(p).mode == "I;16"
    d = read_depth(p)
    assert isinstance(d, DepthFile) and d.depth.dtype == np.float32 and d.depth.shape == (H, W)
    np.testing.assert_allclose(d.depth, raw * 1e-3, rtol=1e-7, atol=0)
    assert "1 mm per unit, the default" in d.source and d.depth_scale == 0.001 and d.camera is None and d.stamp is None
    cam = read_camera(write_json(tmp_path / "camera.json", {"cam_K": K, "width": W, "height": H, "depth_scale": 0.1}))
    d = read_depth(p, camera=cam)
    np.testing.assert_allclose(d.depth, raw * 1e-4, rtol=1e-7)
    assert "0.0001 m per unit from" in d.source and "camera.json" in d.source
    d = read_depth(p, camera=cam, depth_scale=0.00025)  # the explicit scale first
    np.testing.assert_allclose(d.depth, raw * 0.00025, rtol=1e-7)
    assert "0.00025 m per unit given" in d.source
    assert (d.depth == 0).sum() == 5


def test_png_that_is_not_16_bit_single_channel_is_refused(tmp_path: Path) -> None:
    grey = write_png(tmp_path / "grey.png", (depth_mm() // 8).astype(np.uint8))
    refused(r"a depth PNG must be 16-bit single channel, got mode 'L' \(8-bit grey\)", read_depth, grey)
    rgb = write_png(tmp_path / "rgb.png", np.zeros((H, W, 3), np.uint8))
    refused(r"a depth PNG must be 16-bit single channel, got mode 'RGB'", read_depth, rgb)
    jpeg = tmp_path / "depth.png"
    Image.fromarray(np.zeros((H, W), np.uint8)).save(jpeg, format="JPEG")
    refused(r"holds a JPEG image; expected a PNG", read_depth, jpeg)
    cut = tmp_path / "cut.png"
    cut.write_bytes(write_png(tmp_path / "whole.png", depth_mm()).read_bytes()[:200])
    refused(r"damaged|not an image", read_depth, cut)
    text = tmp_path / "text.png"
    text.write_text("not a png")
    refused(r"is not an image PIL reads", read_depth, text)


def test_npy_and_npz_in_metres(tmp_path: Path) -> None:
    metres = depth_mm().astype(np.float64) * 1e-3
    for dtype in (np.float32, np.float64):
        p = tmp_path / f"d_{np.dtype(dtype).name}.npy"
        np.save(p, metres.astype(dtype))
        d = read_depth(p)
        np.testing.assert_array_equal(d.depth, metres.astype(dtype).astype(np.float32))
        assert d.depth_scale is None and "metres" in d.source
    holes = metres.copy()
    holes[0, 0], holes[0, 1], holes[0, 2] = np.nan, np.inf, -1.0  # no measurement, as a stereo camera writes it
    np.save(tmp_path / "holes.npy", holes)
    d = read_depth(tmp_path / "holes.npy")
    assert d.depth[0, 0] == d.depth[0, 1] == d.depth[0, 2] == 0 and np.isfinite(d.depth).all()
    np.save(tmp_path / "c.npy", metres[..., None].astype(np.float32))  # (H, W, 1)
    assert read_depth(tmp_path / "c.npy").depth.shape == (H, W)
    np.save(tmp_path / "u16.npy", depth_mm())  # whole numbers are units, as a PNG's
    d = read_depth(tmp_path / "u16.npy")
    np.testing.assert_allclose(d.depth, metres, rtol=1e-7)
    assert "1 mm per unit" in d.source
    np.savez(tmp_path / "keyed.npz", rgb=np.zeros((H, W, 3)), depth=metres.astype(np.float32))
    np.testing.assert_array_equal(read_depth(tmp_path / "keyed.npz").depth, metres.astype(np.float32))
    np.savez_compressed(tmp_path / "only.npz", metres.astype(np.float32))
    np.testing.assert_array_equal(read_depth(tmp_path / "only.npz").depth, metres.astype(np.float32))


def test_arrays_that_are_not_depth_images_are_refused(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    np.savez(tmp_path / "two.npz", a=np.zeros((H, W)), b=np.zeros((H, W)))
    refused(r"holds arrays 'a', 'b'; expected one named 'depth' or a single array", read_depth, tmp_path / "two.npz")
    np.save(tmp_path / "rgb.npy", np.zeros((H, W, 3), np.float32))
    refused(r"has shape \(48, 64, 3\); expected a 2-D array \(height, width\)", read_depth, tmp_path / "rgb.npy")
    np.save(tmp_path / "flat.npy", np.zeros(W, np.float32))
    refused(r"has shape \(64,\)", read_depth, tmp_path / "flat.npy")
    np.save(tmp_path / "obj.npy", np.array([{"a": 1}], dtype=object), allow_pickle=True)
    refused(r"holds object; expected float32 / float64 metres", read_depth, tmp_path / "obj.npy")
    np.save(tmp_path / "c.npy", np.zeros((H, W), np.complex64))
    refused(r"holds complex64", read_depth, tmp_path / "c.npy")
    (tmp_path / "junk.npy").write_bytes(b"\x93NUMPY garbage")
    refused(r"is not a .npy array", read_depth, tmp_path / "junk.npy")
    (tmp_path / "junk.npz").write_bytes(b"PK not a zip")
    refused(r"is not a readable .npz", read_depth, tmp_path / "junk.npz")
    full = tmp_path / "d.npy"
    np.save(full, np.ones((H, W), np.float32))
    (tmp_path / "cut.npy").write_bytes(full.read_bytes()[:-100])
    refused(r"is damaged", read_depth, tmp_path / "cut.npy")
    (tmp_path / "d.tiff").write_bytes(b"II*\x00")
    refused(r"unknown format '.tiff'; expected .png \(16-bit\), .npy / .npz \(m\), or a ROS bag", read_depth, tmp_path / "d.tiff")
    refused(r"depth image '.*missing.png' is missing", read_depth, tmp_path / "missing.png")
    refused(r"is not a bag; a topic and a message index choose an image of a bag", read_depth, full, topic="/x")
    refused(r"the depth scale must be positive metres per unit, got -1", read_depth, full, depth_scale=-1.0)
    refused(r"the message index must be a whole number >= 0, got -1", read_depth, full, index=-1)
    monkeypatch.setattr(files, "MAX_FILE_BYTES", 1000)
    refused(r"depth image .* is 0 MB; expected at most 0 MB", read_depth, full)
    monkeypatch.setattr(files, "MAX_FILE_BYTES", 512 * 2**20)
    monkeypatch.setattr(files, "MAX_PIXELS", 100)
    refused(r"has 3,072 pixels; expected at most 100", read_depth, full)
    refused(r"is 64x48 pixels; expected at most 100 pixels", read_depth, write_png(tmp_path / "p.png", depth_mm()))


# --- ROS bags -----------------------------------------------------------------------------------


def typestore(ros1: bool = False) -> Any:
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)


def header(ts: Any, sec: int, nanosec: int, frame: str = "camera_depth_optical_frame") -> Any:
    t = ts.types
    stamp = t["builtin_interfaces/msg/Time"](sec=sec, nanosec=nanosec)
    if "seq" in t["std_msgs/msg/Header"].__dataclass_fields__:
        return t["std_msgs/msg/Header"](seq=0, stamp=stamp, frame_id=frame)
    return t["std_msgs/msg/Header"](stamp=stamp, frame_id=frame)


def image_msg(ts: Any, values: np.ndarray, encoding: str, sec: int = 100, pad: int = 0, big: bool = False) -> Any:
    """A sensor_msgs/Image of ``values``, each row followed by ``pad`` bytes, in either byte order."""
    h, w = values.shape
    order = ">" if big else "<"
    rows = values.astype(values.dtype.newbyteorder(order)).view(np.uint8).reshape(h, -1)
    data = np.concatenate([rows, np.full((h, pad), 7, np.uint8)], axis=1).reshape(-1)
    return ts.types["sensor_msgs/msg/Image"](
        header=header(ts, sec, 500_000_000),
        height=h,
        width=w,
        encoding=encoding,
        is_bigendian=int(big),
        step=rows.shape[1] + pad,
        data=data,
    )


def info_msg(ts: Any, k: list[float] = K, d: tuple[float, ...] = (0.05, -0.01, 0.0, 0.0, 0.0), sec: int = 100) -> Any:
    t = ts.types
    roi = t["sensor_msgs/msg/RegionOfInterest"](x_offset=0, y_offset=0, height=0, width=0, do_rectify=False)
    fields = t["sensor_msgs/msg/CameraInfo"].__dataclass_fields__
    kk, dd, rr, pp = ("K", "D", "R", "P") if "K" in fields else ("k", "d", "r", "p")
    return t["sensor_msgs/msg/CameraInfo"](
        header=header(ts, sec, 0),
        height=H,
        width=W,
        distortion_model="plumb_bob",
        binning_x=0,
        binning_y=0,
        roi=roi,
        **{kk: np.array(k, float), dd: np.array(d, float), rr: np.eye(3).ravel(), pp: np.zeros(12)},
    )


DEPTH_TOPIC = "/camera/depth/image_rect_raw"
INFO_TOPIC = "/camera/depth/camera_info"


def write_bag(path: Path, messages: list[tuple[str, Any]], storage: str = "sqlite3", compression: str = "none") -> Path:
    """A bag of ``(topic, message)`` (times 1 ms apart), as rosbags' Writer writes it: a ROS 2 bag
    directory of ``storage`` ('sqlite3' or 'mcap'; zstd ``compression`` 'file', 'message' or
    'storage': MCAP's compressed chunks), or ``ros1`` a ROS 1 .bag."""
    if storage == "ros1":
        from rosbags.rosbag1 import Writer as Writer1

        ts = typestore(ros1=True)
        with Writer1(path) as w1:
            conns: dict[str, Any] = {}
            for i, (topic, msg) in enumerate(messages):
                if topic not in conns:
                    conns[topic] = w1.add_connection(topic, msg.__msgtype__, typestore=ts)
                w1.write(conns[topic], 100 * 10**9 + i * 10**6, ts.serialize_ros1(msg, msg.__msgtype__))
        return path
    from rosbags.rosbag2 import CompressionFormat, CompressionMode, StoragePlugin, Writer

    ts = typestore()
    plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
    w = Writer(path, version=9, storage_plugin=plugin)
    w.set_compression(CompressionMode[compression.upper()], CompressionFormat.ZSTD)
    with w:
        conns = {}
        for i, (topic, msg) in enumerate(messages):
            if topic not in conns:
                conns[topic] = w.add_connection(topic, msg.__msgtype__, typestore=ts)
            w.write(conns[topic], 100 * 10**9 + i * 10**6, ts.serialize_cdr(msg, msg.__msgtype__))
    return path


def camera_bag(path: Path, storage: str) -> tuple[Path, np.ndarray, np.ndarray]:
    ts = typestore(ros1=storage == "ros1")
    mm = depth_mm(1)
    metres = (depth_mm(2) * 1e-3).astype(np.float32)
    messages = [
        (INFO_TOPIC, info_msg(ts)),
        (DEPTH_TOPIC, image_msg(ts, mm, "16UC1", sec=100)),
        ("/camera/color/image_raw", image_msg(ts, np.zeros((H, W * 3), np.uint8), "rgb8")),
        (DEPTH_TOPIC, image_msg(ts, metres, "32FC1", sec=101)),
    ]
    return write_bag(path, messages, storage), mm, metres


@pytest.mark.parametrize("storage", ["sqlite3", "mcap", "ros1"])
def test_bag_of_depth_images_and_camera_info(tmp_path: Path, storage: str) -> None:
    path, mm, metres = camera_bag(tmp_path / ("bag.bag" if storage == "ros1" else "bag"), storage)
    d = read_depth(path, topic=DEPTH_TOPIC)
    np.testing.assert_allclose(d.depth, mm * 1e-3, rtol=1e-7, atol=0)
    assert d.depth_scale == 0.001 and "16UC1; mm" in d.source and f"camera from {INFO_TOPIC}" in d.source
    assert d.stamp == pytest.approx(100.5)
    assert d.camera is not None
    same_camera(d.camera)
    assert d.camera.distortion == (0.05, -0.01, 0.0, 0.0, 0.0)
    second = read_depth(path, topic=DEPTH_TOPIC, index=1)
    np.testing.assert_array_equal(second.depth, metres)
    assert second.depth_scale is None and second.stamp == pytest.approx(101.5)
    check_depth(d)  # the bag's camera is the image's


@pytest.mark.parametrize(("storage", "compression"), [("mcap", "storage"), ("mcap", "file"), ("sqlite3", "message")])
def test_zstd_compressed_bags(tmp_path: Path, storage: str, compression: str) -> None:
    ts = typestore()
    mm = depth_mm(4)
    messages = [(INFO_TOPIC, info_msg(ts)), (DEPTH_TOPIC, image_msg(ts, mm, "16UC1"))]
    bag = write_bag(tmp_path / "bag", messages, storage, compression)
    d = read_depth(bag)
    np.testing.assert_allclose(d.depth, mm * 1e-3, rtol=1e-7)
    assert d.camera is not None
    same_camera(d.camera)


def test_bare_mcap_and_db3_files(tmp_path: Path) -> None:
    """A bare storage file (no metadata.yaml beside it), and a bag folder that lost its metadata.yaml."""
    for storage, suffix in (("mcap", ".mcap"), ("sqlite3", ".db3")):
        bag, mm, _ = camera_bag(tmp_path / f"bag_{storage}", storage)
        (stored,) = bag.glob(f"*{suffix}")
        bare = tmp_path / f"recording{suffix}"
        shutil.copy(stored, bare)
        d = read_depth(bare, topic=DEPTH_TOPIC)
        np.testing.assert_allclose(d.depth, mm * 1e-3, rtol=1e-7)
        assert d.camera is not None
        same_camera(d.camera)
        (bag / "metadata.yaml").unlink()
        np.testing.assert_allclose(read_depth(bag, topic=DEPTH_TOPIC).depth, mm * 1e-3, rtol=1e-7)


def test_bag_image_rows_with_padding_and_big_endian(tmp_path: Path) -> None:
    ts = typestore()
    mm = depth_mm(3)
    bag = write_bag(tmp_path / "bag", [("/depth", image_msg(ts, mm, "16UC1", pad=6, big=True))], "mcap")
    d = read_depth(bag)  # the only image topic; no CameraInfo
    np.testing.assert_allclose(d.depth, mm * 1e-3, rtol=1e-7)
    assert d.camera is None and "no CameraInfo" in d.source
    d = read_depth(bag, depth_scale=1e-4)
    np.testing.assert_allclose(d.depth, mm * 1e-4, rtol=1e-7)


def test_bag_refusals(tmp_path: Path) -> None:
    path, _, _ = camera_bag(tmp_path / "bag", "mcap")
    refused(rf"has 2 image topics: /camera/color/image_raw, {DEPTH_TOPIC}; expected one of them named", read_depth, path)
    refused(
        rf"no topic /x in bag '.*bag'; its image topics: /camera/color/image_raw, {DEPTH_TOPIC}", read_depth, path, topic="/x"
    )
    refused(
        rf"topic {INFO_TOPIC} of bag .* is sensor_msgs/msg/CameraInfo; expected sensor_msgs/msg/Image",
        read_depth,
        path,
        topic=INFO_TOPIC,
    )
    refused(
        r"has encoding 'rgb8'; expected a depth image: 16UC1 \(mm\) or 32FC1 \(m\)",
        read_depth,
        path,
        topic="/camera/color/image_raw",
    )
    refused(rf"has 2 messages on {DEPTH_TOPIC}; message 5 is past the last", read_depth, path, topic=DEPTH_TOPIC, index=5)
    ts = typestore()
    only_info = write_bag(tmp_path / "info_only", [(INFO_TOPIC, info_msg(ts))])
    refused(
        r"has no sensor_msgs/msg/Image topic; its topics: /camera/depth/camera_info \(sensor_msgs/msg/CameraInfo\)",
        read_depth,
        only_info,
    )
    broken = write_bag(
        tmp_path / "broken",
        [(INFO_TOPIC, info_msg(ts, k=[0.0] * 9)), ("/camera/depth/image", image_msg(ts, depth_mm(), "16UC1"))],
    )
    refused(r"camera_info of bag .*: K is all zeros: the camera is not calibrated", read_depth, broken)
    cam = read_camera("600.5,601,31.25,23.75", image_size=(W, H))
    d = read_depth(broken, camera=cam)  # a camera given beside it stands in for the bag's
    assert d.camera is None and "not read" in d.source
    folder = tmp_path / "folder"
    folder.mkdir()
    refused(r"is a directory but not a ROS 2 bag: no metadata.yaml and 0 .mcap / .db3 files", read_depth, folder)
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"\x89MCAP0\r\n garbage")
    refused(r"cannot read bag '.*junk.mcap'", read_depth, junk)


# --- checks -------------------------------------------------------------------------------------


def test_check_depth_accepts_a_real_image_and_drops_what_is_no_measurement() -> None:
    d = depth_mm().astype(np.float64) * 1e-3
    d[1, 1], d[2, 2], d[3, 3], d[4, 4] = np.nan, np.inf, -0.5, -np.inf
    camera = PinholeCamera(600, 600, 32, 24, W, H)
    out = check_depth(d, camera)
    assert out.dtype == np.float32 and out.shape == (H, W)
    assert out[1, 1] == out[2, 2] == out[3, 3] == out[4, 4] == 0
    np.testing.assert_allclose(out[10:30, 20:40], d[10:30, 20:40], rtol=1e-6)
    assert check_depth(d[..., None], camera).shape == (H, W)


def test_check_depth_refusals(tmp_path: Path) -> None:
    camera = PinholeCamera(600, 600, 32, 24, W, H)
    d = depth_mm().astype(np.float64) * 1e-3
    refused(r"the depth image is 48x64 pixels \(width x height\) but its camera's image is 64x48", check_depth, d.T, camera)
    refused(r"has no measurement: all 3,072 pixels are NaN, inf, 0 or negative", check_depth, np.full((H, W), np.nan), camera)
    refused(r"has no measurement", check_depth, np.zeros((H, W)), camera)
    refused(r"has shape \(48, 64, 3\); expected a 2-D image \(height, width\)", check_depth, np.ones((H, W, 3)), camera)
    refused(r"has shape \(3072,\)", check_depth, d.ravel(), camera)
    refused(r"holds <U1", check_depth, np.full((H, W), "a"), camera)
    # a PNG of mm read at 1 m per unit: the table at hundreds of metres
    raw = np.full((H, W), 30, np.uint16)
    p = write_png(tmp_path / "d.png", raw)
    text = refused(
        r"the depth scale 1.0 m per unit puts the median depth at 30.0 m; a camera over a table sees 0.1-3 m",
        check_depth,
        read_depth(p, depth_scale=1.0),
    )
    assert text.endswith("is the scale cm per unit?")  # 30 units: 0.3 m in cm
    wrong = read_depth(write_png(tmp_path / "mm.png", depth_mm()), depth_scale=1.0)
    text = refused(r"the depth scale 1.0 m per unit puts the median depth at 80\d.\d m", check_depth, wrong)
    assert text.endswith("is the scale mm per unit?") and "mm.png" in text
    refused(r"its median depth is 0.001 m; .* is it in metres\?", check_depth, np.full((H, W), 0.001))
    refused(r"its median depth is 800.0 m; .* is it in mm rather than m\?", check_depth, np.full((H, W), 800.0))
    cam = read_camera("600,600,32,24", image_size=(W + 1, H))
    refused(r"but its camera's image is 65x48", check_depth, d, cam)


def test_read_mask(tmp_path: Path) -> None:
    m = np.zeros((H, W), np.uint8)
    m[10:30, 20:40] = 255
    mask = read_mask(write_png(tmp_path / "m.png", m), (H, W))
    assert mask.dtype == bool and mask.sum() == 400 and mask[10, 20] and not mask[0, 0]
    rgb = np.zeros((H, W, 3), np.uint8)
    rgb[5, 6, 1] = 9
    assert read_mask(write_png(tmp_path / "rgb.png", rgb), (H, W)).sum() == 1
    np.save(tmp_path / "m.npy", m > 0)
    np.testing.assert_array_equal(read_mask(tmp_path / "m.npy", (H, W)), m > 0)
    refused(
        r"mask '.*e.png' has no nonzero pixel; expected the part's pixels nonzero",
        read_mask,
        write_png(tmp_path / "e.png", m * 0),
        (H, W),
    )
    refused(r"mask '.*m.png' is 64x48 pixels \(width x height\); the depth image is 48x64", read_mask, tmp_path / "m.png", (W, H))
    refused(r"mask .* unknown format '.jpg'", read_mask, tmp_path / "m.jpg", (H, W))
    refused(r"mask .* is missing", read_mask, tmp_path / "gone.png", (H, W))


def test_parse_roi() -> None:
    assert parse_roi("10,5,20,8", (H, W)) == (10, 5, 20, 8)
    assert parse_roi(" 10.5, 5.2, 20, 8 ", (H, W)) == (10, 5, 21, 9)  # a detector's box, outwards
    assert parse_roi("-5,-5,20,20", (H, W)) == (0, 0, 15, 15)  # clipped to the image
    assert parse_roi("50,40,100,100", (H, W)) == (50, 40, 14, 8)
    refused(r"the ROI '10,5,0,8' is empty: its width and height must be positive pixels", parse_roi, "10,5,0,8", (H, W))
    refused(r"the ROI '100,5,10,8' lies outside the 64x48 image", parse_roi, "100,5,10,8", (H, W))
    refused(r"the ROI '-30,5,10,8' lies outside", parse_roi, "-30,5,10,8", (H, W))
    refused(r"the ROI must be X,Y,W,H in pixels \(4 numbers\), got '10,5,8'", parse_roi, "10,5,8", (H, W))
    refused(r"got 'a,b,c,d'", parse_roi, "a,b,c,d", (H, W))
    refused(r"got 'nan,1,2,3'", parse_roi, "nan,1,2,3", (H, W))

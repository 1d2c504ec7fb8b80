"""The networks: shapes, patches against a slow reference, the GDN frame convention, save/load,
learning on a tiny problem, the curriculum, resuming."""

from __future__ import annotations

import itertools
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from scipy import ndimage

from asmgrasp.errors import InputError
from asmgrasp.models import features, patches
from asmgrasp.models.config import TrainConfig
from asmgrasp.models.examples import Examples
from asmgrasp.models.io import load_model, save_model
from asmgrasp.models.metrics import metrics_of
from asmgrasp.models.nets import THRESHOLDS, GraspNet, NetConfig, gdn_outputs
from asmgrasp.models.train import fit

PIX = 0.0025


@pytest.mark.parametrize(
    ("kind", "family"), [("gqn", None), ("gdn", None), ("iqn", "gear"), ("iqn", "bracket"), ("iqn", "shape")]
)
def test_shapes_and_finite_outputs(kind: str, family: str | None) -> None:
    cfg = NetConfig.for_kind(kind, family)
    net = GraspNet(cfg)
    out = net(torch.randn(17, cfg.in_channels, 32, 32), torch.randn(17, cfg.vector))
    assert out.shape == (17, cfg.outputs) and torch.isfinite(out).all()
    if kind == "iqn":
        assert cfg.outputs == len(THRESHOLDS[family or ""])


def _reference_patch(image: np.ndarray, x: float, y: float, z: float, yaw: float) -> np.ndarray:
    """Slow reference: for every patch pixel, its world point, then scipy's bilinear interpolation."""
    n, p = image.shape[0], patches.PATCH_PIXELS
    step = patches.PATCH_SPAN / p
    out = np.zeros((p, p))
    for r in range(p):
        for c in range(p):
            u, v = (c - (p - 1) / 2) * step, -(r - (p - 1) / 2) * step
            wx = x + u * math.cos(yaw) - v * math.sin(yaw)
            wy = y + u * math.sin(yaw) + v * math.cos(yaw)
            col, row = wx / PIX + (n - 1) / 2, (n - 1) / 2 - wy / PIX
            out[r, c] = ndimage.map_coordinates(image, [[row], [col]], order=1, mode="grid-constant", cval=0.0)[0]
    return out - z


def test_patches_match_a_slow_reference() -> None:
    rng = np.random.default_rng(0)
    images = ndimage.gaussian_filter(rng.random((3, 96, 96)), 2.0).astype(np.float32) * 0.05
    xy = rng.uniform(-0.08, 0.08, (3, 2))
    z = rng.uniform(0.0, 0.03, 3)
    yaw = rng.uniform(-math.pi, math.pi, 3)
    got = patches.extract(torch.from_numpy(images), torch.from_numpy(xy), torch.from_numpy(z), torch.from_numpy(yaw), PIX)
    for b in range(3):
        ref = _reference_patch(images[b].astype(np.float64), *xy[b], z[b], yaw[b])
        assert np.abs(got[b, 0].numpy() - ref).max() < 1e-5
    # one image, many grasps (the planner's path) gives the same patches as one image per grasp
    many = patches.extract(torch.from_numpy(images[:1]), torch.from_numpy(xy), torch.from_numpy(z), torch.from_numpy(yaw), PIX)
    one_each = patches.extract(
        torch.from_numpy(np.repeat(images[:1], 3, 0)), torch.from_numpy(xy), torch.from_numpy(z), torch.from_numpy(yaw), PIX
    )
    assert torch.allclose(many, one_each, atol=1e-6)


def test_gdn_convention_rotates_with_the_scene() -> None:
    """Turn the scene by 90 degrees: the patch is the same, so GDN's grasp-frame output is the same,
    and its world-frame displacement turns by 90 degrees."""
    rng = np.random.default_rng(1)
    image = torch.from_numpy(ndimage.gaussian_filter(rng.random((96, 96)), 2.0).astype(np.float32) * 0.05)
    turned = torch.rot90(image, 1, dims=(0, 1))  # counter-clockwise, as seen from above
    x, y, yaw = 0.013, -0.021, 0.4
    a = patches.extract(image[None], torch.tensor([[x, y]]), torch.tensor([0.01]), torch.tensor([yaw]), PIX)
    b = patches.extract(turned[None], torch.tensor([[-y, x]]), torch.tensor([0.01]), torch.tensor([yaw + math.pi / 2]), PIX)
    assert torch.allclose(a, b, atol=1e-6)
    net = GraspNet(NetConfig.for_kind("gdn"))
    vec = torch.tensor([[0.01, 0.02, -0.005]])
    with torch.no_grad():
        t, th, _ = gdn_outputs(net(a, vec))
    wa = features.displacement_in_world(torch.cat([t, th[:, None]], 1), torch.tensor([yaw]))
    wb = features.displacement_in_world(torch.cat([t, th[:, None]], 1), torch.tensor([yaw + math.pi / 2]))
    assert torch.allclose(wb[:, :2], torch.stack([-wa[:, 1], wa[:, 0]], 1), atol=1e-6)
    assert torch.allclose(wb[:, 2:], wa[:, 2:])
    # and the targets' conversion is its exact inverse
    d = torch.tensor([[0.003, -0.004, 0.001, 0.3]], dtype=torch.float64)
    back = features.displacement_in_world(features.displacement_in_grasp_frame(d, torch.tensor([0.7])), torch.tensor([0.7]))
    assert torch.allclose(back, d)


def test_save_and_load_round_trip_bit_exact(tmp_path: Path) -> None:
    torch.manual_seed(3)
    net = GraspNet(NetConfig.for_kind("iqn", "bracket"))
    save_model(net, tmp_path / "m", {"note": "test"})
    again = load_model(tmp_path / "m")
    assert again.config == net.config
    for (k1, v1), (k2, v2) in zip(net.state_dict().items(), again.state_dict().items(), strict=True):
        assert k1 == k2 and torch.equal(v1, v2)
    x, v = torch.randn(5, 3, 32, 32), torch.randn(5, 7)
    assert torch.equal(net.eval()(x, v), again(x, v))
    with pytest.raises(InputError, match="not a model directory"):
        load_model(tmp_path)
    assert not any(p.suffix in (".pt", ".pth", ".pkl") for p in (tmp_path / "m").iterdir())


def _synthetic(kind: str, n: int, seed: int, family: str = "gear") -> Examples:
    """A tiny problem a working network learns and a broken one cannot: lift iff the patch holds
    material between the fingers; displacement a function of the patch and the vector; insertion
    success an ordinal function of one input."""
    g = torch.Generator().manual_seed(seed)
    patch = torch.zeros(n, 3 if kind == "iqn" else 1, 32, 32)
    height = torch.rand(n, generator=g) * 0.03
    patch[:, 0, 12:20, 12:20] = height.view(-1, 1, 1)
    vec = (torch.rand(n, 7 if kind == "iqn" else 3, generator=g) - 0.5) * 0.04
    fam = torch.zeros(n, dtype=torch.long)
    yaw = (torch.rand(n, generator=g) - 0.5) * 2 * math.pi
    if kind == "gqn":
        target = (height > 0.015).float()
    elif kind == "gdn":
        target = torch.stack([height * 0.5, vec[:, 0] * 0.5, -height * 0.2, (vec[:, 1] * 20).clamp(-1, 1)], 1)
    else:
        k = len(THRESHOLDS[family])
        level = (height / 0.03 * (k + 1)).floor()
        target = (level[:, None] >= torch.arange(1, k + 1)[None, :]).float()
    return Examples(patch, vec, target, yaw, fam)


@pytest.mark.parametrize("kind", ["gqn", "gdn", "iqn"])
def test_each_network_beats_its_trivial_baseline_on_a_tiny_problem(tmp_path: Path, kind: str) -> None:
    family = "gear" if kind == "iqn" else None
    tr, va, te = (_synthetic(kind, n, s) for n, s in ((1200, 0), (300, 1), (300, 2)))
    # the tiny problems are not mirror-symmetric (a displacement follows an input that a reflection turns around)
    cfg = TrainConfig(epochs=12, batch=64, lr=3e-3, patience=4, stage_patience=1, mode="ordinal", symmetry=False)
    m = fit(kind, family, tr, va, te, tmp_path / kind, cfg)
    if kind == "gdn":
        assert m["rmse_mm"] < 0.5 * m["zero_rmse_mm"], m
    else:
        assert 1 - m["accuracy"] < 0.5 * (1 - m["prior_accuracy"]), m  # at most half the prior's errors
        assert m["auc"] > 0.9, m
    assert (tmp_path / kind / "metrics.json").is_file() and (tmp_path / kind / "learning_curves.png").is_file()
    assert list((tmp_path / kind / "tb").iterdir())  # TensorBoard events


def test_curriculum_advances_and_ends_on_the_final_threshold(tmp_path: Path) -> None:
    tr, va, te = (_synthetic("iqn", n, s) for n, s in ((600, 0), (200, 1), (200, 2)))
    cfg = TrainConfig(epochs=30, batch=64, lr=3e-3, patience=3, stage_patience=1, mode="curriculum")
    m = fit("iqn", "gear", tr, va, te, tmp_path / "cur", cfg)
    stages = [r["stage"] for r in m["history"]]
    assert stages[0] == 0 and stages[-1] == len(THRESHOLDS["gear"]) - 1
    assert all(b >= a for a, b in itertools.pairwise(stages))  # never goes back
    assert len(m["curve"]) == len(m["history"])
    direct = fit("iqn", "gear", tr, va, te, tmp_path / "dir", TrainConfig(epochs=5, batch=64, mode="direct"))
    assert {r["stage"] for r in direct["history"]} == {0}


def test_training_into_a_model_that_is_not_its_run_is_refused(tmp_path: Path) -> None:
    """A directory holding a trained model without this run's checkpoint (a shipped model's copy)
    is not written over; the finished run's own directory reruns as before."""
    tr, va, te = (_synthetic("gqn", n, s) for n, s in ((200, 0), (60, 1), (60, 2)))
    cfg = TrainConfig(epochs=2, batch=64)
    fit("gqn", None, tr, va, te, tmp_path / "m", cfg)
    fit("gqn", None, tr, va, te, tmp_path / "m", cfg)  # the same command again: resumes its own, finished run
    for name in ("checkpoint.json", "checkpoint.safetensors"):
        (tmp_path / "m" / name).unlink()
    before = (tmp_path / "m" / "model.safetensors").read_bytes()
    with pytest.raises(InputError, match=r"holds a trained model \(model.safetensors, config.json\).*use a new --out"):
        fit("gqn", None, tr, va, te, tmp_path / "m", cfg)
    assert (tmp_path / "m" / "model.safetensors").read_bytes() == before


def test_a_killed_training_resumes_to_the_same_weights(tmp_path: Path) -> None:
    tr, va, te = (_synthetic("gqn", n, s) for n, s in ((400, 0), (100, 1), (100, 2)))
    cfg = TrainConfig(epochs=5, batch=64, patience=10)
    fit("gqn", None, tr, va, te, tmp_path / "whole", cfg)
    with pytest.raises(KeyboardInterrupt):
        fit("gqn", None, tr, va, te, tmp_path / "resumed", cfg, interrupt_after=2)
    fit("gqn", None, tr, va, te, tmp_path / "resumed", cfg)
    a, b = load_model(tmp_path / "whole"), load_model(tmp_path / "resumed")
    for v1, v2 in zip(a.state_dict().values(), b.state_dict().values(), strict=True):
        assert torch.equal(v1, v2)
    assert metrics_of(a, te)["accuracy"] == metrics_of(b, te)["accuracy"]


def test_train_cli_errors(tmp_path: Path) -> None:
    r = subprocess.run(
        [sys.executable, "-m", "asmgrasp", "train", "iqn", "--data", str(tmp_path), "--out", str(tmp_path / "m")],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 2 and "--family" in r.stderr and "Traceback" not in r.stderr
    r = subprocess.run(
        [sys.executable, "-m", "asmgrasp", "train", "gqn", "--data", str(tmp_path), "--out", str(tmp_path / "m")],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 2 and "not a dataset" in r.stderr


def test_ddp_under_torchrun_needs_no_code_changes(tmp_path: Path) -> None:
    """Two CPU processes (gloo) train one GQN; rank 0 alone writes the model and its metrics."""
    from asmgrasp.data.collect import CollectSpec, collect

    spec = CollectSpec("grasps", seed=3, trials_per_part=4, generate=(("bracket", 10), ("gear", 10), ("shape", 10)))
    collect(spec, tmp_path / "ds", workers=2, progress=False, warn=lambda m: None)
    torchrun = Path(sys.executable).with_name("torchrun")
    cmd = [str(torchrun), "--standalone", "--nproc_per_node", "2", "-m", "asmgrasp", "train", "gqn"]
    cmd += ["--data", str(tmp_path / "ds"), "--out", str(tmp_path / "m"), "--epochs", "2", "--no-progress"]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    assert r.stdout.count("gqn ->") == 1  # one report: rank 0's
    net = load_model(tmp_path / "m")
    assert net.config.kind == "gqn"


def test_the_curriculum_reaches_the_final_threshold_within_any_budget(tmp_path: Path) -> None:
    tr, va, te = (_synthetic("iqn", n, s) for n, s in ((300, 0), (100, 1), (100, 2)))
    cfg = TrainConfig(epochs=8, batch=64, patience=8, stage_patience=100, mode="curriculum")  # never "converges"
    m = fit("iqn", "gear", tr, va, te, tmp_path / "cur", cfg)
    assert m["history"][-1]["stage"] == len(THRESHOLDS["gear"]) - 1
    assert (tmp_path / "cur" / "best" / "model.safetensors").is_file()  # a model of the final stage was kept


def test_the_uncertainty_head_is_calibrated_on_a_synthetic_problem(tmp_path: Path) -> None:
    """A GDN on a problem whose noise is known: the displacement along the closing axis has a
    standard deviation of 2 mm for grasps on one side of the centre and 10 mm on the other (the
    rest 1 mm), the mean a function of the same input. The head must find both spreads (within 30%),
    cover about 68% / 95% of the errors with 1 / 2 sigma, and rank the noisy grasps above the quiet."""
    from asmgrasp.models.config import TrainConfig
    from asmgrasp.models.examples import Examples, predict
    from asmgrasp.models.features import predicted_std
    from asmgrasp.models.nets import gdn_outputs
    from asmgrasp.models.train import fit

    def make(n: int, seed: int) -> Examples:
        rng = np.random.default_rng(seed)
        side = rng.choice([-1.0, 1.0], n)
        vector = np.stack([0.02 * side, rng.uniform(-0.02, 0.02, n), np.zeros(n)], 1)
        sx = np.where(side > 0, 0.010, 0.002)
        target = np.stack(
            [0.004 * side + rng.normal(0, 1, n) * sx, rng.normal(0, 0.001, n), rng.normal(0, 0.001, n), rng.normal(0, 0.01, n)], 1
        )
        return Examples(
            torch.zeros(n, 1, 32, 32),
            torch.from_numpy(vector).float(),
            torch.from_numpy(target).float(),
            torch.zeros(n),
            torch.zeros(n, dtype=torch.long),
        )

    train, val, test = make(2500, 0), make(500, 1), make(1500, 2)
    # one thread, whatever the tests before set (the sums, hence the run, depend on the thread
    # count), and a constant learning rate: decayed on plateau, the quiet group's spread stalled at
    # 1.8x its truth with one thread
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        m = fit(
            "gdn",
            None,
            train,
            val,
            test,
            tmp_path / "gdn",
            TrainConfig(epochs=40, patience=40, lr=3e-3, uncertainty=True, symmetry=False, lr_decay=1.0),
        )
    finally:
        torch.set_num_threads(threads)
    u = m["uncertainty"]
    assert 0.60 <= u["coverage_1sigma"][0] <= 0.76 and 0.90 <= u["coverage_2sigma"][0] <= 0.98, u
    _, _, logvar = gdn_outputs(predict(load_model(tmp_path / "gdn"), test))
    std = predicted_std(logvar.double())[:, 0].numpy()
    noisy = test.vector[:, 0].numpy() > 0
    assert abs(np.median(std[noisy]) / 0.010 - 1) < 0.3 and abs(np.median(std[~noisy]) / 0.002 - 1) < 0.3, (
        np.median(std[noisy]),
        np.median(std[~noisy]),
    )
    assert u["spearman"] > 0.3 and u["rmse_mm_lowest_std"]["50"] < 0.5 * u["rmse_mm_lowest_std"]["100"]
    assert (tmp_path / "gdn" / "calibration.png").stat().st_size > 5_000


def test_mirror_is_the_grasp_turned_by_pi_and_the_mirrored_part() -> None:
    """Reflecting both grasp-frame axes must give exactly what the same grasp at theta + pi gives
    (patch, vector, target); reflecting one axis what the mirrored image under the mirrored grasp
    gives."""
    from asmgrasp.types import PIXEL_SIZE

    rng = np.random.default_rng(4)
    image = torch.from_numpy(ndimage.gaussian_filter(rng.random((1, 96, 96)), 3).astype(np.float32) * 0.03)
    pose = torch.tensor([[0.01, -0.02, 0.0, math.cos(0.35), 0.0, 0.0, math.sin(0.35)]], dtype=torch.float64)
    grasp = torch.tensor([[0.012, -0.007, 0.004, 0.3]], dtype=torch.float64)
    turned = grasp.clone()
    turned[0, 3] = grasp[0, 3] + math.pi
    centre = torch.tensor([[0.01, -0.02, 0.015]], dtype=torch.float64)
    disp = torch.tensor([[0.003, -0.004, 0.001, 0.05]], dtype=torch.float64)
    out = {}
    for name, g in (("a", grasp), ("b", turned)):
        geo = features.geometry(pose, g, centre)
        geo["xy"], geo["z"] = geo["xy"].float(), geo["z"].float()
        patch = patches.extract(image, geo["xy"], geo["z"], geo["yaw"].float(), PIXEL_SIZE)
        ctx = features.part_context(image, geo, PIXEL_SIZE, torch.tensor([1]))
        config = NetConfig.for_kind("gdn", uncertainty=True, context=True)
        vector = features.net_vector(config, geo["to_centre"], ctx)
        target = features.displacement_in_grasp_frame(disp, geo["yaw"]).float()
        out[name] = (patch, vector, target)
    minus = torch.tensor([-1])
    p, v, t = features.mirror(config, *out["a"], minus, minus)
    assert torch.allclose(p, out["b"][0], atol=1e-5)
    assert torch.allclose(v, out["b"][1], atol=1e-6) and torch.allclose(t, out["b"][2], atol=1e-6)
    # one reflection (across the closing axis): the mirrored image (rows flipped: y -> -y) under the
    # mirrored grasp (the pose and the grasp reflected in y), which turns dtheta around
    p1, v1, t1 = features.mirror(config, *out["a"], torch.tensor([1]), minus)
    geo = features.geometry(pose, grasp, centre)
    flip_y = torch.from_numpy(np.ascontiguousarray(image.numpy()[:, ::-1, :]))
    xy = geo["xy"].clone()
    xy[:, 1] = -xy[:, 1]
    mirrored = patches.extract(flip_y, xy.float(), geo["z"].float(), -geo["yaw"].float(), PIXEL_SIZE)
    assert torch.allclose(p1, mirrored, atol=1e-5)
    va = out["a"][1]
    assert torch.allclose(v1[:, [1, 4]], -va[:, [1, 4]]) and torch.allclose(v1[:, [0, 2, 3, 5]], va[:, [0, 2, 3, 5]])
    assert torch.allclose(t1[:, [0, 2]], out["a"][2][:, [0, 2]]) and torch.allclose(t1[:, [1, 3]], -out["a"][2][:, [1, 3]])


def test_tiny_weights_load_as_zero_and_change_nothing(tmp_path: Path) -> None:
    """Denormal-range weights (what weight decay leaves of dead weights) are zero once loaded; the
    outputs are the same bit for bit."""
    torch.manual_seed(0)
    net = GraspNet(NetConfig.for_kind("gqn"))
    with torch.no_grad():
        w = net.trunk.fc[1].weight
        w[:, ::3] = 1e-39  # denormal in float32
    save_model(net, tmp_path / "m", {})
    again = load_model(tmp_path / "m")
    assert int((again.trunk.fc[1].weight == 0).sum()) >= w.numel() // 3
    x, v = torch.rand(64, 1, 32, 32) * 0.02, torch.randn(64, 3) * 0.02
    with torch.no_grad():
        assert torch.equal(net.eval()(x, v), again(x, v))

"""The in-hand network route against the registration (issue 28's second route): a small CNN in
the spirit of the paper's networks, trained self-supervised on the in-hand depth image (the
simulator knows every trial's true displacement), with GDN's prediction as an input, compared with
GDN alone and with the registration (small_gicp GICP, :mod:`asmgrasp.planner.observe`) on the same
views of novel test parts.

Data: per novel part (all three families; train and test parts from different generator seeds)
one plan (``api.plan(part, seed=index)``), then its best grasp and runners-up each run ``--trials``
times (the plan's own trial and redraws of its noise: the same pose and image, so GDN's prediction
stays the one for that situation). Each lifted trial gives the in-hand view's depth image, GDN's
prediction for that grasp and the target: ``displacement_of(part, g, None, truth)`` with the
simulator's pose of the held part. The network predicts the residual (truth minus GDN) in the
hand's frame (the image turns with the hand), centre x, y, z in mm and yaw in degrees.

Inputs after the conv trunk: GDN's prediction and the prior's part centre and yaw in the hand's
frame, the family one-hot and the part's bounding-box size (the robot knows the mesh, as the
registration does). Metrics on the test views: the centre error (mm, the xyz norm of estimate
minus truth) RMSE / median / max and the yaw error RMSE (deg), for GDN, the network and the
registration (on the views it trusts; the share refused beside it); a learning curve over the
share of training parts. The collected views are cached per part under ``--cache``.

    .venv/bin/python benchmarks/inhand_network.py [--train-parts 80 --test-parts 15 --trials 2 --seed 0]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import time
from pathlib import Path
from typing import Any, cast

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np

FAMILIES = ("bracket", "gear", "shape")
CAMERA_DISTANCE = 0.15  # m: the in-hand camera's default distance below the grasp point
BACKGROUND = 0.05  # m beyond the camera distance: where a ray met nothing
DEPTH_UNIT = 0.01  # m per input unit (cm)
DEG = 180.0 / math.pi


def _rot(v: np.ndarray, yaw: float) -> np.ndarray:
    """``v``'s x, y turned by ``-yaw`` (world-aligned -> the hand's frame)."""
    c, s = math.cos(yaw), math.sin(yaw)
    out = np.array(v, dtype=float).copy()
    out[0], out[1] = c * v[0] + s * v[1], -s * v[0] + c * v[1]
    return out


def _wrap(a: Any) -> Any:
    return (np.asarray(a) + math.pi) % (2 * math.pi) - math.pi


def _expected_depth(sim: Any, camera: Any, prior: Any) -> np.ndarray:
    """The depth image the robot expects: the part's mesh put at ``prior`` in the scene and cast
    from the believed camera pose, without noise and without the fingers (m; inf: nothing)."""
    import mujoco

    from asmgrasp.sim.inhand import _directions, _frame

    m, d = sim.model, sim.data
    a = sim.ids.part_qpos
    saved = d.qpos[a : a + 7].copy()
    d.qpos[a : a + 3], d.qpos[a + 3 : a + 7] = prior.position, prior.quaternion
    mujoco.mj_kinematics(m, d)
    hand = np.asarray(sim.hand_pose(), dtype=float)
    frame = _frame(camera, float(hand[3]))
    origin = hand[:3] - camera.distance * frame[:, 2]
    dirs = _directions(camera, frame)
    n = len(dirs)
    geomid, dist = np.full(n, -1, dtype=np.int32), np.full(n, -1.0)
    groups = np.array([0, 1, 0, 0, 0, 0], dtype=np.uint8)  # the part's pieces only
    mujoco.mj_multiRay(m, d, origin, dirs.ravel(), groups, False, -1, geomid, dist, None, n, 2.0)
    d.qpos[a : a + 7] = saved
    mujoco.mj_kinematics(m, d)
    return np.where(geomid >= 0, dist, np.inf).reshape(camera.pixels, camera.pixels).astype(np.float32)


def _collect_part(family: str, gen_seed: int, index: int, trials: int, with_registration: bool) -> dict[str, np.ndarray]:
    """The lifted views of one novel part: depth images, features, GDN's estimate, the truth and
    (``with_registration``) the registration's displacement on the same view (nan: refused)."""
    from asmgrasp import api
    from asmgrasp.planner.observe import ObserveConfig, displacement_of, prior_pose, register
    from asmgrasp.sim.inhand import InHandCamera, render_in_hand
    from asmgrasp.sim.insert import InsertionSimulator

    part = api.generate_part(family, seed=gen_seed, index=index)
    planned = api.plan(part, seed=index)
    sim = InsertionSimulator(part)
    camera, cfg = InHandCamera(), ObserveConfig()
    centre = np.asarray(part.geometric_center)
    size_mm = np.asarray(part.size) * 1e3
    scored = [planned.plan.best, *planned.plan.runners_up]
    rows: dict[str, list[Any]] = {k: [] for k in ("depth", "expected", "feat", "est", "true", "reg", "yaw", "grasp", "trial")}
    for j, sc in enumerate(scored):
        if sc.displacement is None:
            continue
        est = sc.displacement
        for t in range(trials):
            g = sim.run(sc.grasp, index, redraw=None if t == 0 else t)
            if not g.lifted:
                continue
            truth = sim.part_pose_now()
            view = render_in_hand(sim, camera, np.random.default_rng([gen_seed, index, j, t, 0x1A4D]))
            prior = prior_pose(part, g, None, est)
            true = displacement_of(part, g, None, truth).as_array()
            held = g.snapshots["held"]["hand"]
            yaw_h = float(held[3])
            prior_c = _rot(prior.apply(centre) - np.asarray(held[:3]), yaw_h) * 1e3  # mm, hand frame
            prior_yaw = float(_wrap(prior.yaw - yaw_h))
            e = est.as_array()
            feat = np.concatenate(
                [
                    _rot(e[:3], yaw_h) * 1e3,
                    [e[3] * DEG],
                    prior_c,
                    [math.sin(prior_yaw), math.cos(prior_yaw)],
                    size_mm,
                    [float(f == family) for f in FAMILIES],
                ]
            )
            reg = np.full(4, np.nan)
            if with_registration:
                found = register(part, view, prior, cfg)
                if found.pose is not None:
                    reg = displacement_of(part, g, None, found.pose).as_array()
            rows["depth"].append(view.depth.astype(np.float32))
            rows["expected"].append(_expected_depth(sim, camera, prior))
            rows["feat"].append(feat)
            rows["est"].append(e)
            rows["true"].append(true)
            rows["reg"].append(reg)
            rows["yaw"].append(yaw_h)
            rows["grasp"].append(j)
            rows["trial"].append(t)
    px = (0, camera.pixels, camera.pixels)
    shapes = {"depth": px, "expected": px, "feat": (0, 16), "est": (0, 4), "true": (0, 4), "reg": (0, 4)}
    out: dict[str, np.ndarray] = {}
    for k, v in rows.items():
        out[k] = np.asarray(v, dtype=np.float32 if k in ("depth", "expected") else float) if v else np.zeros(shapes.get(k, (0,)))
    return out


def collect(split: str, gen_seed: int, parts: int, trials: int, cache: Path, with_registration: bool) -> dict[str, np.ndarray]:
    """All parts' views of a split, each part's cached as .npz (a rerun loads it)."""
    cache.mkdir(parents=True, exist_ok=True)
    chunks: list[dict[str, np.ndarray]] = []
    t0 = time.perf_counter()
    for family in FAMILIES:
        for index in range(parts):
            path = cache / f"{split}_{family}_s{gen_seed}_i{index}_t{trials}_r{int(with_registration)}_v2.npz"
            if path.exists():
                with np.load(path) as z:
                    d = {k: z[k] for k in z.files}
            else:
                d = _collect_part(family, gen_seed, index, trials, with_registration)
                np.savez_compressed(path, **cast(dict[str, Any], d))
            d["family"] = np.full(len(d["true"]), FAMILIES.index(family))
            d["part"] = np.full(len(d["true"]), FAMILIES.index(family) * 100000 + index)
            chunks.append(d)
        n = sum(len(c["true"]) for c in chunks)
        print(f"[{split}] {family}: {parts} parts done, {n} lifted views so far, {time.perf_counter() - t0:.0f} s", flush=True)
    return {k: np.concatenate([c[k] for c in chunks]) for k in chunks[0]}


def _targets(d: dict[str, np.ndarray], residual: bool) -> np.ndarray:
    """The network's target in the hand's frame: centre mm, yaw deg (truth, or truth minus GDN)."""
    out = np.zeros((len(d["true"]), 4))
    for i in range(len(out)):
        delta = d["true"][i] - (d["est"][i] if residual else 0.0)
        out[i, :3] = _rot(delta[:3], float(d["yaw"][i])) * 1e3
        out[i, 3] = float(_wrap(delta[3])) * DEG
    return out


def _estimate(d: dict[str, np.ndarray], pred: np.ndarray, residual: bool) -> np.ndarray:
    """The network's prediction back as a world-aligned displacement (m, rad)."""
    out = np.zeros((len(pred), 4))
    for i in range(len(pred)):
        yaw = float(d["yaw"][i])
        c, s = math.cos(yaw), math.sin(yaw)
        p = pred[i]
        world = np.array([c * p[0] - s * p[1], s * p[0] + c * p[1], p[2]]) * 1e-3
        out[i, :3] = world + (d["est"][i][:3] if residual else 0.0)
        out[i, 3] = float(_wrap(p[3] / DEG + (d["est"][i][3] if residual else 0.0)))
    return out


def _channels(depth: np.ndarray) -> list[np.ndarray]:
    hit = np.isfinite(depth)
    return [np.where(hit, depth - CAMERA_DISTANCE, BACKGROUND) / DEPTH_UNIT, hit.astype(np.float32)]


def _images(d: dict[str, np.ndarray], prior_image: bool) -> np.ndarray:
    """The view's depth minus the camera distance (cm; nothing hit: a constant background) and its
    hit mask; with ``prior_image`` the expected view at GDN's prior likewise (two more channels)."""
    chans = _channels(d["depth"]) + (_channels(d["expected"]) if prior_image else [])
    return np.stack(chans, axis=1).astype(np.float32)


def _net(n_in: int, n_feat: int) -> Any:
    import torch
    from torch import nn

    class InHandNet(nn.Module):
        def __init__(self) -> None:
            super().__init__()
            self.trunk = nn.Sequential(
                nn.Conv2d(n_in, 16, 5, stride=2, padding=2),
                nn.ReLU(),
                nn.Conv2d(16, 32, 3, stride=2, padding=1),
                nn.ReLU(),
                nn.Conv2d(32, 64, 3, stride=2, padding=1),
                nn.ReLU(),
                nn.Conv2d(64, 64, 3, stride=2, padding=1),
                nn.ReLU(),
                nn.Flatten(),
                nn.Linear(64 * 6 * 6, 128),
                nn.ReLU(),
            )
            self.head = nn.Sequential(nn.Linear(128 + n_feat, 128), nn.ReLU(), nn.Linear(128, 64), nn.ReLU(), nn.Linear(64, 4))

        def forward(self, x: Any, f: Any) -> Any:
            return self.head(torch.cat([self.trunk(x), f], dim=1))

    return InHandNet()


def train(
    data: dict[str, np.ndarray],
    train_idx: np.ndarray,
    val_idx: np.ndarray,
    residual: bool,
    prior_image: bool,
    args: argparse.Namespace,
) -> tuple[Any, dict[str, Any]]:
    """Adam on smooth L1 (mm, deg), early stopping on the validation parts' loss."""
    import torch

    torch.manual_seed(args.seed)
    rng = np.random.default_rng(args.seed)
    x = torch.from_numpy(_images(data, prior_image))
    f_raw = data["feat"]
    mu, sd = f_raw[train_idx].mean(0), f_raw[train_idx].std(0) + 1e-6
    f = torch.from_numpy(((f_raw - mu) / sd).astype(np.float32))
    y = torch.from_numpy(_targets(data, residual).astype(np.float32))
    net = _net(x.shape[1], f.shape[1])
    opt = torch.optim.Adam(net.parameters(), lr=args.lr, weight_decay=1e-5)
    loss_fn = torch.nn.SmoothL1Loss(beta=1.0)
    best: tuple[float, dict[str, Any], int] | None = None
    t0, stale, epoch = time.perf_counter(), 0, 0

    def val_loss() -> float:
        net.eval()
        with torch.no_grad():
            v = torch.from_numpy(val_idx)
            return float(loss_fn(net(x[v], f[v]), y[v]))

    for epoch in range(1, args.epochs + 1):
        net.train()
        order = rng.permutation(train_idx)
        for b in range(0, len(order), args.batch):
            idx = torch.from_numpy(order[b : b + args.batch])
            opt.zero_grad()
            loss = loss_fn(net(x[idx], f[idx]), y[idx])
            loss.backward()
            opt.step()
        vl = val_loss()
        if best is None or vl < best[0]:
            best, stale = (vl, {k: v.clone() for k, v in net.state_dict().items()}, epoch), 0
        else:
            stale += 1
        if epoch % 5 == 0 or stale == 0:
            print(
                f"  epoch {epoch}: val loss {vl:.3f} (best {best[0]:.3f} @ {best[2]}), {time.perf_counter() - t0:.0f} s",
                flush=True,
            )
        if stale >= args.patience or time.perf_counter() - t0 > args.max_train_s:
            break
    assert best is not None
    net.load_state_dict(best[1])
    net.eval()

    def predict(d: dict[str, np.ndarray]) -> np.ndarray:
        with torch.no_grad():
            xi = torch.from_numpy(_images(d, prior_image))
            fi = torch.from_numpy(((d["feat"] - mu) / sd).astype(np.float32))
            p = np.concatenate([net(xi[b : b + 256], fi[b : b + 256]).numpy() for b in range(0, len(xi), 256)])
        return _estimate(d, p, residual)

    info = {"epochs": epoch, "best_epoch": best[2], "val_loss": round(best[0], 4), "train_s": round(time.perf_counter() - t0, 1)}
    return predict, info


def metrics(estimate: np.ndarray, true: np.ndarray) -> dict[str, Any]:
    """Centre error (mm) RMSE / median / max and yaw RMSE (deg) over the rows ``estimate`` has."""
    ok = ~np.isnan(estimate).any(axis=1)
    e = np.linalg.norm(estimate[ok, :3] - true[ok, :3], axis=1) * 1e3
    yaw = _wrap(estimate[ok, 3] - true[ok, 3]) * DEG
    if not ok.any():
        return {"n": 0}
    return {
        "n": int(ok.sum()),
        "refused": round(float(1 - ok.mean()), 3),
        "rmse_mm": round(float(np.sqrt(np.mean(e**2))), 3),
        "median_mm": round(float(np.median(e)), 3),
        "max_mm": round(float(e.max()), 3),
        "yaw_rmse_deg": round(float(np.sqrt(np.mean(yaw**2))), 3),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--train-parts", type=int, default=80, help="novel training parts per family")
    ap.add_argument("--test-parts", type=int, default=15, help="novel test parts per family")
    ap.add_argument("--trials", type=int, default=2, help="trials per grasp (the best and the runners-up) on training parts")
    ap.add_argument("--test-trials", type=int, default=1, help="trials per grasp on test parts")
    ap.add_argument("--train-seed", type=int, default=101, help="the generator seed of the training parts")
    ap.add_argument("--test-seed", type=int, default=202, help="the generator seed of the test parts")
    ap.add_argument("--seed", type=int, default=0, help="the network's seed (init, batches, validation split)")
    ap.add_argument("--val-share", type=float, default=0.15, help="share of training parts held out for early stopping")
    ap.add_argument("--epochs", type=int, default=80)
    ap.add_argument("--patience", type=int, default=12)
    ap.add_argument("--batch", type=int, default=64)
    ap.add_argument("--lr", type=float, default=1e-3)
    ap.add_argument("--max-train-s", type=float, default=180.0, help="wall-clock cap per training run")
    ap.add_argument("--curve", default="0.25,0.5", help="shares of the training parts for the learning curve ('' for none)")
    ap.add_argument("--no-direct", action="store_true", help="skip the direct-target ablation")
    ap.add_argument("--cache", default="/tmp/helper_net_data")
    ap.add_argument("--out", default="docs/results/inhand_network.json")
    ap.add_argument("--collect-only", action="store_true", help="collect (and cache) the views, train nothing")
    args = ap.parse_args()
    import torch

    torch.set_num_threads(1)
    t_start = time.perf_counter()
    cache = Path(args.cache)
    train_data = collect("train", args.train_seed, args.train_parts, args.trials, cache, False)
    test_data = collect("test", args.test_seed, args.test_parts, args.test_trials, cache, True)
    collect_s = time.perf_counter() - t_start
    if args.collect_only:
        return
    print(
        f"collected {len(train_data['true'])} training and {len(test_data['true'])} test views in {collect_s:.0f} s", flush=True
    )

    rng = np.random.default_rng(args.seed)
    parts = np.unique(train_data["part"])
    val_parts = rng.choice(parts, size=max(1, round(args.val_share * len(parts))), replace=False)
    is_val = np.isin(train_data["part"], val_parts)
    val_idx = np.flatnonzero(is_val)
    fit_parts = rng.permutation(np.setdiff1d(parts, val_parts))
    true = test_data["true"]
    reg = test_data["reg"]
    trusted = ~np.isnan(reg).any(axis=1)

    def evaluate(pred: np.ndarray) -> dict[str, Any]:
        return {"all": metrics(pred, true), "registration_trusted": metrics(np.where(trusted[:, None], pred, np.nan), true)}

    results: dict[str, Any] = {
        "gdn": evaluate(test_data["est"]),
        "registration": metrics(reg, true),
    }
    print("gdn", results["gdn"], flush=True)
    print("registration", results["registration"], flush=True)
    # two networks: "network" (the view alone, the paper's kind) and "network_prior_image" (with the
    # expected view at GDN's prior as two more channels), each on a share of the training parts
    curves: dict[str, list[dict[str, Any]]] = {}
    preds: dict[str, np.ndarray] = {}
    shares = [float(s) for s in args.curve.split(",") if s.strip()] + [1.0]
    for name, prior_image in (("network", False), ("network_prior_image", True)):
        curves[name] = []
        for share in shares:
            keep = fit_parts[: max(1, round(share * len(fit_parts)))]
            train_idx = np.flatnonzero(np.isin(train_data["part"], keep))
            print(f"training {name} (residual) on {share:.0%} of the training parts: {len(train_idx)} views", flush=True)
            predict, info = train(train_data, train_idx, val_idx, True, prior_image, args)
            preds[name] = predict(test_data)
            point = {"share": share, "train_parts": len(keep), "train_views": len(train_idx), **info, **evaluate(preds[name])}
            print(name, point, flush=True)
            curves[name].append(point)
        results[name] = curves[name][-1]
    if not args.no_direct:
        train_idx = np.flatnonzero(~is_val)
        print(f"training network (direct target, ablation) on all training parts: {len(train_idx)} views", flush=True)
        predict, info = train(train_data, train_idx, val_idx, False, False, args)
        results["network_direct"] = {**info, **evaluate(predict(test_data))}
        print("network_direct", results["network_direct"], flush=True)
    fam = {}
    for k, family in enumerate(FAMILIES):
        m = test_data["family"] == k
        fam[family] = {
            "views": int(m.sum()),
            "gdn": metrics(test_data["est"][m], true[m]),
            **{name: metrics(p[m], true[m]) for name, p in preds.items()},
            "registration": metrics(reg[m], true[m]),
        }
        print(family, fam[family], flush=True)
    results["per_family"] = fam
    out = {
        "config": {**vars(args), "families": list(FAMILIES), "grasps_per_plan": "best + runners-up", "torch_threads": 1},
        "counts": {
            "train_views": int((~is_val).sum()),
            "val_views": int(is_val.sum()),
            "train_parts": int(len(parts) - len(val_parts)),
            "val_parts": len(val_parts),
            "test_views": len(true),
            "test_parts": len(np.unique(test_data["part"])),
            "registration_trusted": int(trusted.sum()),
        },
        "centre_error": results,
        "learning_curve": {
            name: [
                {k: p[k] for k in ("share", "train_parts", "train_views", "best_epoch", "train_s")} | {"all": p["all"]} for p in c
            ]
            for name, c in curves.items()
        },
        "collect_s": round(collect_s, 1),
        "wall_s": round(time.perf_counter() - t_start, 1),
    }
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(out, indent=1) + "\n")
    print(json.dumps(out))


if __name__ == "__main__":
    main()

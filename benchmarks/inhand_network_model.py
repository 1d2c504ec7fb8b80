"""``benchmarks/inhand_network.py``'s network: a small CNN on the in-hand view (and GDN's prediction,
the prior's pose, the family, the part's size) predicting the displacement, or its residual after
GDN, in the hand's frame; its training (Adam on smooth L1, early stopping) and the metrics of an
estimate against the truth."""

from __future__ import annotations

import argparse
import math
import time
from typing import Any

import numpy as np

from benchmarks.inhand_network_views import BACKGROUND, CAMERA_DISTANCE, DEG, DEPTH_UNIT, to_hand, wrap


def _targets(d: dict[str, np.ndarray], residual: bool) -> np.ndarray:
    """The network's target in the hand's frame: centre mm, yaw deg (truth, or truth minus GDN)."""
    out = np.zeros((len(d["true"]), 4))
    for i in range(len(out)):
        delta = d["true"][i] - (d["est"][i] if residual else 0.0)
        out[i, :3] = to_hand(delta[:3], float(d["yaw"][i])) * 1e3
        out[i, 3] = float(wrap(delta[3])) * DEG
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
        out[i, 3] = float(wrap(p[3] / DEG + (d["est"][i][3] if residual else 0.0)))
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
    yaw = wrap(estimate[ok, 3] - true[ok, 3]) * DEG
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

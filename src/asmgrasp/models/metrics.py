"""How well a network does: its training loss, and the held-out metrics of GQN (accuracy, ROC-AUC,
calibration), GDN (RMS errors, the predicted spread's calibration) and IQN (per threshold), each
beside the trivial baseline."""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
import torch.nn.functional as F

from asmgrasp.models import features, patches
from asmgrasp.models.examples import Examples, predict
from asmgrasp.models.nets import GraspNet, gdn_outputs
from asmgrasp.parts.registry import family_codes


def loss_of(net: GraspNet, out: torch.Tensor, target: torch.Tensor, weights: torch.Tensor | None = None) -> torch.Tensor:
    kind = net.config.kind
    if kind == "gqn":
        return F.binary_cross_entropy_with_logits(out[:, 0], target)
    if kind == "gdn":
        t_true = target[:, :3] * 100.0  # cm
        angle = target[:, 3]
        pred = torch.cat([out[:, :3], out[:, 3:5]], dim=1)
        truth = torch.cat([t_true, torch.sin(angle)[:, None], torch.cos(angle)[:, None]], dim=1)
        if net.config.uncertainty:
            logvar = out[:, 5:9].clamp(-8, 8)
            err = torch.cat([(pred[:, :3] - truth[:, :3]) ** 2, ((pred[:, 3:] - truth[:, 3:]) ** 2).sum(1, keepdim=True)], dim=1)
            return (0.5 * (err * torch.exp(-logvar) + logvar)).mean()
        return F.mse_loss(pred, truth)
    # iqn: weights over the thresholds pick the curriculum stage, the final one, or all
    per = F.binary_cross_entropy_with_logits(out, target, reduction="none").mean(0)
    w = weights if weights is not None else torch.ones_like(per)
    return (per * w).sum() / w.sum()


def auc(scores: np.ndarray, labels: np.ndarray) -> float:
    """ROC-AUC by the rank statistic (ties averaged); NaN with one class only."""
    labels = labels.astype(bool)
    pos, neg = labels.sum(), (~labels).sum()
    if pos == 0 or neg == 0:
        return float("nan")
    order = np.argsort(scores, kind="mergesort")
    ranks = np.empty(len(scores))
    sorted_scores = scores[order]
    i = 0
    while i < len(scores):
        j = i
        while j + 1 < len(scores) and sorted_scores[j + 1] == sorted_scores[i]:
            j += 1
        ranks[order[i : j + 1]] = (i + j) / 2 + 1
        i = j + 1
    return float((ranks[labels].sum() - pos * (pos + 1) / 2) / (pos * neg))


def calibration(prob: np.ndarray, labels: np.ndarray, bins: int = 10) -> dict[str, Any]:
    edges = np.linspace(0, 1, bins + 1)
    which = np.clip(np.digitize(prob, edges) - 1, 0, bins - 1)
    rows, ece = [], 0.0
    for b in range(bins):
        sel = which == b
        if sel.any():
            conf, acc = float(prob[sel].mean()), float(labels[sel].mean())
            rows.append([float(edges[b]), float(edges[b + 1]), int(sel.sum()), conf, acc])
            ece += sel.mean() * abs(conf - acc)
    return {"ece": float(ece), "bins": rows}


def _ranks(x: np.ndarray) -> np.ndarray:
    r = np.empty(len(x))
    r[np.argsort(x, kind="mergesort")] = np.arange(len(x))
    return r


def uncertainty_calibration(error: np.ndarray, std: np.ndarray, bins: int = 8) -> dict[str, Any]:
    """How well a predicted spread matches the errors: ``error`` and ``std`` (N, 3) in m (x, y, z).
    Coverage of the 1- and 2-sigma intervals per component (a Gaussian's: 68% and 95%); the Spearman
    correlation of the predicted translational std with the actual error; the RMSE (mm) of the 10,
    25, 50 and 100% of grasps with the lowest predicted std; and ``bins``: per quantile bin of the
    predicted std, [mean predicted std (mm), observed RMS error (mm), count] (one per component
    summed: the translation's)."""
    error, std = np.asarray(error, float), np.asarray(std, float)
    n = len(error)
    if n == 0:
        return {"n": 0}
    z = np.abs(error) / np.maximum(std, 1e-12)
    s = np.linalg.norm(std, axis=1)
    e = np.linalg.norm(error, axis=1)
    order = np.argsort(s, kind="mergesort")
    spearman = float(np.corrcoef(_ranks(s), _ranks(e))[0, 1]) if n > 2 else float("nan")
    rows = []
    for chunk in np.array_split(order, min(bins, n)):
        if len(chunk):
            rows.append([float(s[chunk].mean() * 1e3), float(np.sqrt((e[chunk] ** 2).mean()) * 1e3), len(chunk)])
    return {
        "n": n,
        "coverage_1sigma": [float(x) for x in (z <= 1).mean(0)],
        "coverage_2sigma": [float(x) for x in (z <= 2).mean(0)],
        "spearman": spearman,
        "rmse_mm_lowest_std": {
            str(q): float(np.sqrt((e[order[: max(1, round(n * q / 100))]] ** 2).mean()) * 1e3) for q in (10, 25, 50, 100)
        },
        "bins": rows,
    }


def metrics_of(net: GraspNet, ex: Examples, mode: str = "curriculum") -> dict[str, Any]:
    """Held-out metrics with the trivial baselines beside them."""
    out = predict(net, ex)
    kind = net.config.kind
    if kind == "gqn":
        return _gqn_metrics(out, ex)
    if kind == "gdn":
        return _gdn_metrics(out, ex)
    return _iqn_metrics(net, out, ex)


def _gqn_metrics(out: torch.Tensor, ex: Examples) -> dict[str, Any]:
    """GQN: accuracy beside always guessing the commoner outcome, ROC-AUC, calibration."""
    prob = torch.sigmoid(out[:, 0]).numpy()
    y = ex.target.numpy()
    prior = float(y.mean()) if len(y) else float("nan")
    return {
        "n": len(y),
        "accuracy": float(((prob > 0.5) == (y > 0.5)).mean()) if len(y) else float("nan"),
        "prior_accuracy": max(prior, 1 - prior),
        "auc": auc(prob, y),
        "calibration": calibration(prob, y),
    }


def _gdn_metrics(out: torch.Tensor, ex: Examples) -> dict[str, Any]:
    """GDN: RMS errors in the world frame beside predicting no displacement, overall and per family;
    with log-variances, how well the predicted spread matches the errors (grasp frame)."""
    t, theta, logvar = gdn_outputs(out)
    pred_grasp = torch.cat([t, theta[:, None]], 1).double()
    truth_grasp = ex.target.double()
    pred_world = features.displacement_in_world(pred_grasp, ex.yaw.double())
    true_world = features.displacement_in_world(truth_grasp, ex.yaw.double())
    err_t = (pred_world[:, :3] - true_world[:, :3]).norm(dim=1).numpy()
    err_r = patches.wrap(pred_world[:, 3] - true_world[:, 3]).abs().numpy()
    zero_t = true_world[:, :3].norm(dim=1).numpy()
    zero_r = patches.wrap(true_world[:, 3]).abs().numpy()
    res: dict[str, Any] = {**_rms_errors(err_t, err_r, zero_t, zero_r), "per_family": {}}
    std = None if logvar is None else features.predicted_std(logvar.double())
    if std is not None:
        res["uncertainty"] = uncertainty_calibration((pred_grasp[:, :3] - truth_grasp[:, :3]).numpy(), std[:, :3].numpy())
    for name, code in family_codes().items():
        sel = (ex.family == code).numpy()
        if sel.any():
            res["per_family"][name] = _rms_errors(err_t[sel], err_r[sel], zero_t[sel], zero_r[sel])
            if std is not None:
                res["per_family"][name]["uncertainty"] = uncertainty_calibration(
                    (pred_grasp[sel, :3] - truth_grasp[sel, :3]).numpy(), std[sel, :3].numpy()
                )
    return res


def _rms_errors(err_t: np.ndarray, err_r: np.ndarray, zero_t: np.ndarray, zero_r: np.ndarray) -> dict[str, Any]:
    """RMS of the translation (m in, mm out) and rotation (rad in, deg out) errors, GDN's and zero's."""
    return {
        "n": len(err_t),
        "rmse_mm": float(np.sqrt((err_t**2).mean()) * 1e3),
        "rmse_deg": float(np.degrees(np.sqrt((err_r**2).mean()))),
        "zero_rmse_mm": float(np.sqrt((zero_t**2).mean()) * 1e3),
        "zero_rmse_deg": float(np.degrees(np.sqrt((zero_r**2).mean()))),
    }


def _iqn_metrics(net: GraspNet, out: torch.Tensor, ex: Examples) -> dict[str, Any]:
    """IQN: per threshold, accuracy beside the prior's and ROC-AUC; the headline numbers are the
    final threshold's."""
    prob = torch.sigmoid(out).numpy()
    y = ex.target.numpy()
    stages = []
    for k in range(y.shape[1] if y.ndim == 2 else 0):
        prior = float(y[:, k].mean()) if len(y) else float("nan")
        stages.append(
            {
                "threshold": net.config.thresholds[k],
                "accuracy": float(((prob[:, k] > 0.5) == (y[:, k] > 0.5)).mean()) if len(y) else float("nan"),
                "prior_accuracy": max(prior, 1 - prior),
                "auc": auc(prob[:, k], y[:, k]),
            }
        )
    final = stages[-1] if stages else {"accuracy": float("nan"), "auc": float("nan"), "prior_accuracy": float("nan")}
    return {
        "n": len(y),
        "accuracy": final["accuracy"],
        "auc": final["auc"],
        "prior_accuracy": final["prior_accuracy"],
        "stages": stages,
    }

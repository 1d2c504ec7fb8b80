"""The plots a training run writes beside its model: the learning curves, and per network GQN's
calibration, GDN's predicted-against-true displacements (and its spread's calibration), IQN's
validation accuracy at the final threshold."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import torch

from asmgrasp.models import features
from asmgrasp.models.examples import Examples, predict
from asmgrasp.models.nets import GraspNet, gdn_outputs


def training_plots(net: GraspNet, ex: Examples, history: list[dict[str, Any]], metrics: dict[str, Any], out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from asmgrasp.io import save_figure

    fig, ax = plt.subplots(figsize=(5, 3.2), dpi=110)
    ep = [r["epoch"] for r in history]
    ax.plot(ep, [r["train_loss"] for r in history], label="train")
    ax.plot(ep, [r["val_loss"] for r in history], label="validation")
    ax.set_xlabel("epoch")
    ax.set_ylabel("loss")
    ax.legend(fontsize=7)
    ax.set_title(f"{net.config.kind}{' ' + net.config.family if net.config.family else ''}: learning curves", fontsize=9)
    save_figure(fig, out / "learning_curves.png")
    if net.config.kind == "gqn":
        rows = metrics["calibration"]["bins"]
        fig, ax = plt.subplots(figsize=(3.6, 3.4), dpi=110)
        ax.plot([0, 1], [0, 1], color="gray", linestyle="--")
        ax.plot([r[3] for r in rows], [r[4] for r in rows], marker="o")
        ax.set_xlabel("predicted P(lift)")
        ax.set_ylabel("observed lift rate")
        ax.set_title(f"GQN calibration (ECE {metrics['calibration']['ece']:.3f})", fontsize=9)
        save_figure(fig, out / "calibration.png")
    elif net.config.kind == "gdn":
        raw = predict(net, ex)
        t, theta, _ = gdn_outputs(raw)
        pred = features.displacement_in_world(torch.cat([t, theta[:, None]], 1).double(), ex.yaw.double()).numpy()
        true = features.displacement_in_world(ex.target.double(), ex.yaw.double()).numpy()
        fig, axes = plt.subplots(1, 4, figsize=(12, 3.0), dpi=110)
        for j, (ax, label, scale) in enumerate(
            zip(axes, ("dx (mm)", "dy (mm)", "dz (mm)", "dtheta (deg)"), (1e3, 1e3, 1e3, 180 / math.pi), strict=True)
        ):
            ax.scatter(true[:, j] * scale, pred[:, j] * scale, s=3, alpha=0.4)
            lim = np.percentile(np.abs(true[:, j] * scale), 98) + 1e-9
            ax.plot([-lim, lim], [-lim, lim], color="gray", linestyle="--")
            ax.set_xlabel(f"true {label}", fontsize=8)
            ax.set_ylabel("predicted", fontsize=8)
        fig.tight_layout()
        save_figure(fig, out / "predicted_vs_true.png")
        if "uncertainty" in metrics:
            calibration_figure(metrics, out / "calibration.png")
    else:
        fig, ax = plt.subplots(figsize=(5, 3.2), dpi=110)
        ax.plot(ep, [r.get("val_accuracy_final", math.nan) for r in history], marker="o")
        ax.set_xlabel("epoch")
        ax.set_ylabel("validation accuracy, final threshold")
        ax.set_title("IQN", fontsize=9)
        save_figure(fig, out / "curve.png")


def calibration_figure(metrics: dict[str, Any], path: Path) -> Path:
    """GDN's predicted spread against the error it makes: per quantile bin of the predicted
    translational std, the observed RMS error (a calibrated head lies on the diagonal), overall and
    per family."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from asmgrasp.io import save_figure

    fig, ax = plt.subplots(figsize=(4.4, 3.8), dpi=110)
    curves = [("all", metrics["uncertainty"])] + [
        (f, m["uncertainty"]) for f, m in metrics.get("per_family", {}).items() if "uncertainty" in m
    ]
    top = 1.0
    for name, u in curves:
        rows = np.array(u["bins"])
        if len(rows):
            ax.plot(rows[:, 0], rows[:, 1], marker="o", markersize=3, label=f"{name} (Spearman {u['spearman']:.2f})")
            top = max(top, float(rows[:, :2].max()))
    ax.plot([0, top], [0, top], color="gray", linestyle="--", linewidth=1)
    ax.set_xlabel("predicted std of the translation (mm)", fontsize=8)
    ax.set_ylabel("observed RMS error (mm)", fontsize=8)
    ax.set_title("GDN uncertainty calibration (held-out parts)", fontsize=9)
    ax.legend(fontsize=6)
    return save_figure(fig, path)

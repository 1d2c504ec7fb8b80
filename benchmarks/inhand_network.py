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

import json
import os
import sys
import time
from pathlib import Path
from typing import Any

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # as a script: benchmarks.*

from benchmarks import common
from benchmarks.common import FAMILIES
from benchmarks.inhand_network_model import metrics, train
from benchmarks.inhand_network_views import collect


def main() -> None:
    ap = common.parser(__doc__)
    ap.add_argument("--train-parts", type=int, default=80, help="novel training parts per family")
    ap.add_argument("--test-parts", type=int, default=15, help="novel test parts per family")
    common.add(ap, trials=(2, "trials per grasp (the best and the runners-up) on training parts"))
    ap.add_argument("--test-trials", type=int, default=1, help="trials per grasp on test parts")
    ap.add_argument("--train-seed", type=int, default=101, help="the generator seed of the training parts")
    ap.add_argument("--test-seed", type=int, default=202, help="the generator seed of the test parts")
    common.add(ap, seed=(0, "the network's seed (init, batches, validation split)"))
    ap.add_argument("--val-share", type=float, default=0.15, help="share of training parts held out for early stopping")
    ap.add_argument("--epochs", type=int, default=80)
    ap.add_argument("--patience", type=int, default=12)
    ap.add_argument("--batch", type=int, default=64)
    ap.add_argument("--lr", type=float, default=1e-3)
    ap.add_argument("--max-train-s", type=float, default=180.0, help="wall-clock cap per training run")
    ap.add_argument("--curve", default="0.25,0.5", help="shares of the training parts for the learning curve ('' for none)")
    ap.add_argument("--no-direct", action="store_true", help="skip the direct-target ablation")
    ap.add_argument("--cache", default="/tmp/helper_net_data")
    common.add(ap, out="docs/results/inhand_network.json")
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
    common.emit(out)


if __name__ == "__main__":
    main()

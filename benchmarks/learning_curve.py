"""Learning curves: does more data pay, and where?

Trains GQN, GDN (from GQN, with its uncertainty head) and the IQNs (ordinal, as the planner uses them)
on growing subsets of one grasp dataset and one insertion dataset: the parts of each family whose
index is below N, for each N of ``--points``; the validation and test sets are the *full* datasets'
(the same held-out parts for every point). Reports per point GQN AUC, GDN RMSE (all held-out lifted
grasps and the 25% GDN is surest about, per family), IQN AUC per family, and, with
``--eval-parts``, the full cascade's task measure on novel parts (``asmgrasp evaluate``, paired,
fresh seed ``--eval-seed``). The insertion records were corrected by the datasets' own GDN (trained
on all of the grasp data), and IQN reads that GDN's spread, so IQN's curve is that of its own
examples only. Examples are built once and the smaller training sets taken from them.

Writes ``--out``/learning_curve.png and prints one JSON line last (key ``points``). Made from the
``medium`` reproduction's datasets:

    .venv/bin/python benchmarks/learning_curve.py --grasps runs/medium/grasps --insertions runs/medium/insertions \\
        --points 125,250,500,1000 --eval-parts 20
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # as a script: benchmarks.*

from benchmarks import common

FAMILIES = ("bracket", "gear", "shape")


def _subset(ex: Any, mask: Any) -> Any:
    import torch

    from asmgrasp.models.examples import Examples

    m = torch.from_numpy(mask)
    return Examples(ex.patch[m], ex.vector[m], ex.target[m], ex.yaw[m], ex.family[m])


def _load(args: argparse.Namespace) -> dict[str, Any]:
    """Every kind's examples, loaded once: the training split with each record's part index (to
    take the smaller datasets from), the full validation and test splits."""
    from asmgrasp.data.store import Dataset
    from asmgrasp.models.config import TrainConfig
    from asmgrasp.models.examples import example_rows, load_examples

    context = TrainConfig().context
    grasps, inserts = Dataset(args.grasps), Dataset(args.insertions)
    out: dict[str, Any] = {}
    for kind, family, ds in (("gqn", None, grasps), ("gdn", None, grasps), *(("iqn", f, inserts) for f in FAMILIES)):
        key = kind if family is None else f"iqn_{family}"
        index = ds.field("part_index", example_rows(ds, kind, "train", family))
        out[key] = {
            "train": load_examples(ds, kind, "train", family, context),
            "index": index,
            "val": load_examples(ds, kind, "val", family, context),
            "test": load_examples(ds, kind, "test", family, context),
        }
    return out


def _point(args: argparse.Namespace, n: int, data: dict[str, Any]) -> dict[str, Any]:
    from asmgrasp.models.config import TrainConfig
    from asmgrasp.models.train import fit

    out = args.out / f"n{n}"
    cfg = TrainConfig(epochs=args.epochs, seed=args.seed)
    res: dict[str, Any] = {"parts_per_family": n}

    def run(key: str, kind: str, family: str | None, config: Any, init: Any = None) -> dict[str, Any]:
        d = data[key]
        train = _subset(d["train"], d["index"] < n)
        if key == "gqn":
            res["grasp_records"] = len(train)
        return fit(kind, family, train, d["val"], d["test"], out / key, config, init=init)

    m = run("gqn", "gqn", None, cfg)
    res["gqn_auc"] = m["auc"]
    m = run("gdn", "gdn", None, cfg, out / "gqn")
    res["gdn_rmse_mm"] = {f: v["rmse_mm"] for f, v in m["per_family"].items()}
    res["gdn_rmse_mm_surest_25"] = {f: v["uncertainty"]["rmse_mm_lowest_std"]["25"] for f, v in m["per_family"].items()}
    res["iqn_auc"] = {}
    for f in FAMILIES:
        icfg = TrainConfig(epochs=args.epochs, seed=args.seed, mode="ordinal")
        res["iqn_auc"][f] = run(f"iqn_{f}", "iqn", f, icfg, out / "gqn")["auc"]
    if args.eval_parts:
        from asmgrasp.pipeline.evaluate import EvalConfig, evaluate

        res["cascade"] = {}
        for f in FAMILIES:
            e = evaluate(
                EvalConfig(f, args.eval_parts, 2, args.eval_seed, 1000, 2, bootstrap=200),
                str(out),
                out / "eval" / f,
                progress=False,
            )
            res["cascade"][f] = {
                "measure_mean": e["variants"]["full"]["measure_mean"],
                "lift_rate": e["variants"]["full"]["lift_rate"],
                "gqn_only": e["variants"]["gqn_only"]["measure_mean"],
            }
    if not args.keep:
        for name in ("gqn", "gdn", *[f"iqn_{f}" for f in FAMILIES]):
            shutil.rmtree(out / name / "tb", ignore_errors=True)
    return res


def main() -> None:
    ap = common.parser(__doc__)
    ap.add_argument("--grasps", type=Path, required=True)
    ap.add_argument("--insertions", type=Path, required=True)
    ap.add_argument("--points", default="125,250,500,1000", help="parts per family, comma-separated")
    ap.add_argument("--epochs", type=int, default=30)
    common.add(ap, seed=0)
    ap.add_argument("--eval-parts", type=int, default=0, help="novel parts per family for the cascade's measure (0: none)")
    ap.add_argument("--eval-seed", type=int, default=31337)
    ap.add_argument("--keep", action="store_true", help="keep the TensorBoard logs")
    ap.add_argument("--out", type=Path, default=Path("runs/bench/learning_curve"))
    args = ap.parse_args()
    from tqdm import tqdm

    points = [int(p) for p in args.points.split(",")]
    data = _load(args)
    rows = []
    for n in tqdm(points, unit="point"):
        rows.append(_point(args, n, data))
        print(json.dumps(rows[-1]), flush=True)
    _plot(rows, args.out)
    common.emit({"benchmark": "learning_curve", "grasps": str(args.grasps), "insertions": str(args.insertions), "points": rows})


def _plot(rows: list[dict[str, Any]], out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from asmgrasp.io import save_figure

    n = [r["parts_per_family"] for r in rows]
    panels = 4 if "cascade" in rows[0] else 3
    fig, axes = plt.subplots(1, panels, figsize=(3.6 * panels, 3.2), dpi=110)
    axes[0].plot(n, [r["gqn_auc"] for r in rows], marker="o")
    axes[0].set_ylabel("GQN AUC", fontsize=8)
    for f in FAMILIES:
        (line,) = axes[1].plot(n, [r["gdn_rmse_mm"][f] for r in rows], marker="o", label=f"{f}: all")
        axes[1].plot(
            n,
            [r["gdn_rmse_mm_surest_25"][f] for r in rows],
            marker="x",
            linestyle="--",
            color=line.get_color(),
            label=f"{f}: surest 25%",
        )
        axes[2].plot(n, [r["iqn_auc"][f] for r in rows], marker="o", label=f)
        if panels == 4:
            axes[3].plot(n, [r["cascade"][f]["measure_mean"] for r in rows], marker="o", label=f)
    axes[1].set_ylabel("GDN RMSE, held-out parts (mm)", fontsize=8)
    axes[2].set_ylabel("IQN AUC (final threshold)", fontsize=8)
    if panels == 4:
        axes[3].set_ylabel("full cascade: error measure (mm, lower is better)", fontsize=8)
    for ax in axes:
        ax.set_xscale("log")
        ax.set_xlabel("parts per family (35 grasps each)", fontsize=8)
        if ax is not axes[0]:
            ax.legend(fontsize=6)
        ax.grid(alpha=0.3)
    fig.suptitle("Learning curves (held-out parts)", fontsize=9)
    fig.tight_layout()
    out.mkdir(parents=True, exist_ok=True)
    save_figure(fig, out / "learning_curve.png")


if __name__ == "__main__":
    main()

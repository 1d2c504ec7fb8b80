"""The paper's Fig. 7: IQN trained with the curriculum against IQN trained directly on the final
threshold (and, ours, on every threshold at once), with the same data and the same budget.

For each family: three trainings on an insertion dataset, ``--epochs`` epochs each with early
stopping off (the same budget), the curriculum advancing after ``--stage-patience`` epochs without
progress; validation accuracy on the final threshold after every epoch. Writes ``--out``/fig7.png
and prints, last, one JSON line per family with each mode's final and best validation accuracy and
its held-out (test) accuracy and AUC on the final threshold.
Run: ``.venv/bin/python benchmarks/iqn_curriculum.py --data runs/insertions_m [--epochs 30]``.
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # as a script: benchmarks.*

from benchmarks import common

MODES = ("curriculum", "direct", "ordinal")


def main() -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from asmgrasp.data.store import Dataset
    from asmgrasp.io import save_figure
    from asmgrasp.models.config import TrainConfig
    from asmgrasp.models.examples import load_examples
    from asmgrasp.models.train import fit

    parser = common.parser(__doc__)
    parser.add_argument("--data", required=True, help="an insertion dataset")
    parser.add_argument("--epochs", type=int, default=30)
    parser.add_argument("--stage-patience", type=int, default=2)
    common.add(parser, families="bracket,gear,shape", out="runs/iqn_curriculum")
    args = parser.parse_args()
    ds = Dataset(args.data)
    families = args.families.split(",")
    fig, axes = plt.subplots(1, len(families), figsize=(4.3 * len(families), 3.3), dpi=110, squeeze=False)
    report = {}
    for ax, family in zip(axes[0], families, strict=True):
        tr, va, te = (load_examples(ds, "iqn", s, family) for s in ("train", "val", "test"))
        held = te if len(te) else va
        rows = {}
        for mode in MODES:
            cfg = TrainConfig(epochs=args.epochs, patience=args.epochs, stage_patience=args.stage_patience, mode=mode)
            with tempfile.TemporaryDirectory() as tmp:
                m = fit("iqn", family, tr, va, held, Path(tmp), cfg)
            curve = [r["val_accuracy_final"] for r in m["history"]]
            rows[mode] = {
                "val_accuracy_final_epoch": round(curve[-1], 4),
                "val_accuracy_best": round(max(curve), 4),
                "test_accuracy": round(m["accuracy"], 4),
                "test_auc": round(m["auc"], 4),
                "prior_accuracy": round(m["prior_accuracy"], 4),
                "stages_seen": sorted({r["stage"] for r in m["history"]}),
            }
            ax.plot(range(1, len(curve) + 1), curve, label=mode)
            print(family, mode, rows[mode], flush=True)
        ax.axhline(rows["direct"]["prior_accuracy"], color="gray", linestyle=":", label="class prior (test)")
        ax.set_title(f"IQN {family}: {len(tr)} training examples", fontsize=9)
        ax.set_xlabel("epoch")
        ax.set_ylabel("validation accuracy, final threshold")
        ax.legend(fontsize=7)
        report[family] = {"examples": {"train": len(tr), "val": len(va), "held_out": len(held)}, **rows}
    fig.tight_layout()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    print(f"picture: {save_figure(fig, out / 'fig7.png')}", flush=True)
    common.emit({"epochs": args.epochs, "families": report})


if __name__ == "__main__":
    main()

"""Which of GDN's additions pay: the part's context, the mirror symmetries, the learning-rate decay.

Trains GDN (uncertainty head on, from scratch, seed 0, one thread per run, the runs in parallel
processes) on one grasp dataset with the additions switched on one after another, and reports the
held-out RMSE per family, the RMSE of the 25% of grasps each GDN is surest about, and the Spearman
correlation of its predicted spread with its error. One JSON line last (key ``variants``).

    .venv/bin/python benchmarks/gdn_inputs.py --data runs/medium/grasps
"""

from __future__ import annotations

import multiprocessing as mp
import sys
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # as a script: benchmarks.*

from benchmarks import common

VARIANTS = {
    "paper_inputs": {"context": False, "symmetry": False, "lr_decay": 1.0},
    "context": {"context": True, "symmetry": False, "lr_decay": 1.0},
    "context_symmetry": {"context": True, "symmetry": True, "lr_decay": 1.0},
    "context_symmetry_lr_decay": {"context": True, "symmetry": True, "lr_decay": 0.5},
}


def _run(job: tuple[str, str, str]) -> dict[str, Any]:
    import torch

    from asmgrasp.models.config import TrainConfig
    from asmgrasp.models.train import train

    name, data, out = job
    torch.set_num_threads(1)
    m = train("gdn", data, Path(out) / name, config=TrainConfig(**VARIANTS[name]), progress=False)  # type: ignore[arg-type]
    return {
        "variant": name,
        "rmse_mm": m["rmse_mm"],
        "epochs": m["epochs"],
        "per_family": {
            f: {
                "rmse_mm": v["rmse_mm"],
                "rmse_mm_surest_25": v["uncertainty"]["rmse_mm_lowest_std"]["25"],
                "spearman": v["uncertainty"]["spearman"],
            }
            for f, v in m["per_family"].items()
        },
    }


def main() -> None:
    ap = common.parser(__doc__)
    ap.add_argument("--data", required=True)
    common.add(ap, out="runs/bench/gdn_inputs")
    ap.add_argument("--processes", type=int, default=2)
    args = ap.parse_args()
    jobs = [(name, args.data, args.out) for name in VARIANTS]
    with mp.get_context("spawn").Pool(args.processes) as pool:
        rows = pool.map(_run, jobs, chunksize=1)
    print("| variant | RMSE mm (all) | bracket / gear / shape | surest 25%: bracket / gear / shape | epochs |")
    print("|---|---|---|---|---|")
    for r in rows:
        pf = r["per_family"]
        fams = ("bracket", "gear", "shape")
        print(
            f"| {r['variant']} | {r['rmse_mm']:.2f} | "
            + " / ".join(f"{pf[f]['rmse_mm']:.2f}" for f in fams)
            + " | "
            + " / ".join(f"{pf[f]['rmse_mm_surest_25']:.2f}" for f in fams)
            + f" | {r['epochs']} |"
        )
    common.emit({"benchmark": "gdn_inputs", "data": args.data, "variants": rows})


if __name__ == "__main__":
    main()

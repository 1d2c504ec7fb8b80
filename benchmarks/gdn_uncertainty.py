"""Does a GDN trained with ``--uncertainty`` know when it is wrong? On the dataset's held-out (test)
lifted grasps: the coverage of its predicted 1- and 2-sigma intervals per translation component
(grasp frame; Gaussian ideal 68% and 95%), the rank correlation of its predicted spread with its
actual error, and the RMSE on the half it is surest about against the other half. Prints one JSON
line last. Run: ``.venv/bin/python benchmarks/gdn_uncertainty.py --data runs/grasps_m --model runs/models_m/gdn_unc``.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # as a script: benchmarks.*

from benchmarks import common


def _ranks(x: np.ndarray) -> np.ndarray:
    return np.argsort(np.argsort(x)).astype(float)


def main() -> None:
    from asmgrasp.data.store import Dataset
    from asmgrasp.models.examples import load_examples, predict
    from asmgrasp.models.io import load_model
    from asmgrasp.models.nets import gdn_outputs

    parser = common.parser(__doc__)
    parser.add_argument("--data", required=True)
    parser.add_argument("--model", required=True)
    args = parser.parse_args()
    net = load_model(args.model)
    if not net.config.uncertainty:
        raise SystemExit(f"{args.model} was not trained with --uncertainty")
    ex = load_examples(Dataset(args.data), "gdn", "test")
    t, _, logvar = gdn_outputs(predict(net, ex))
    assert logvar is not None
    err = (t - ex.target[:, :3]).numpy() * 1e3  # mm, grasp frame
    std = torch.exp(0.5 * logvar[:, :3].clamp(-8, 8)).numpy() * 10.0  # cm -> mm
    z = np.abs(err) / std
    total, spread = np.linalg.norm(err, axis=1), np.linalg.norm(std, axis=1)
    sure = spread <= np.median(spread)
    result = {
        "n": len(err),
        "within_1_sigma": [round(float(v), 3) for v in (z < 1).mean(axis=0)],
        "within_2_sigma": [round(float(v), 3) for v in (z < 2).mean(axis=0)],
        "spearman_spread_error": round(float(np.corrcoef(_ranks(spread), _ranks(total))[0, 1]), 3),
        "rmse_mm_surest_half": round(float(np.sqrt((total[sure] ** 2).mean())), 2),
        "rmse_mm_other_half": round(float(np.sqrt((total[~sure] ** 2).mean())), 2),
    }
    common.emit(result)


if __name__ == "__main__":
    main()

"""Training and inference speed of the three networks on this machine's CPU.

Training: ``--steps`` Adam steps on batches of ``--batch`` random examples per network (forward,
loss, backward, step). Inference: one depth image and 1000 candidate grasps: patch extraction
(height patch and the two masks, one sampling pass) and GQN, GDN and IQN on all 1000, the median of
``--repeats`` runs; also the extraction alone and a trunk with a full-resolution first layer (the
slower design this one replaced) as the baseline. Prints, last, one JSON line with
``train_samples_per_s`` (gqn, gdn, iqn), ``infer_ms_1000`` and ``infer_ratio_vs_full_res_trunk``.
Run: ``.venv/bin/python benchmarks/train_throughput.py``.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np
import torch
from torch import nn

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # as a script: benchmarks.*

from benchmarks import common


def main() -> None:
    from asmgrasp.models import features, patches
    from asmgrasp.models.metrics import loss_of
    from asmgrasp.models.nets import GraspNet, NetConfig

    parser = common.parser(__doc__)
    parser.add_argument("--batch", type=int, default=128)
    parser.add_argument("--steps", type=int, default=30)
    parser.add_argument("--repeats", type=int, default=15)
    args = parser.parse_args()
    torch.manual_seed(0)
    rates = {}
    for kind, family in (("gqn", None), ("gdn", None), ("iqn", "gear")):
        cfg = NetConfig.for_kind(kind, family)
        net = GraspNet(cfg)
        opt = torch.optim.Adam(net.parameters(), lr=1e-3)
        x = torch.randn(args.batch, cfg.in_channels, 32, 32) * 0.01
        v = torch.randn(args.batch, cfg.vector) * 0.01
        t = (
            torch.rand(args.batch)
            if kind == "gqn"
            else torch.randn(args.batch, 4) * 0.01
            if kind == "gdn"
            else torch.rand(args.batch, cfg.outputs).round()
        )
        for step in range(args.steps + 3):
            if step == 3:
                t0 = time.perf_counter()
            loss = loss_of(net, net(x, v), t)
            opt.zero_grad()
            loss.backward()
            opt.step()
        rates[kind] = round(args.steps * args.batch / (time.perf_counter() - t0), 1)
        print(kind, "train samples/s", rates[kind], flush=True)

    nets = {k: GraspNet(NetConfig.for_kind(k, "gear")).eval() for k in ("gqn", "gdn", "iqn")}
    rng = np.random.default_rng(0)
    depth = torch.from_numpy(rng.random((1, 96, 96)).astype(np.float32) * 0.03)
    masks = features.mask_images(depth, torch.zeros(1, 2), 0.0025)
    xy = torch.from_numpy(rng.uniform(-0.05, 0.05, (1000, 2)).astype(np.float32))
    z = torch.full((1000,), 0.01)
    yaw = torch.from_numpy(rng.uniform(-np.pi, np.pi, 1000).astype(np.float32))
    v3, v7 = torch.randn(1000, 3) * 0.01, torch.randn(1000, 7) * 0.01

    def full() -> float:
        t0 = time.perf_counter()
        p = patches.extract(depth, xy, z, yaw, 0.0025, masks=masks)
        nets["gqn"](p[:, :1], v3)
        nets["gdn"](p[:, :1], v3)
        nets["iqn"](p, v7)
        return time.perf_counter() - t0

    def extract_only() -> float:
        t0 = time.perf_counter()
        patches.extract(depth, xy, z, yaw, 0.0025, masks=masks)
        return time.perf_counter() - t0

    full_res = nn.Sequential(  # the baseline: a first layer at full resolution, then as ours
        nn.Conv2d(1, 16, 5, padding=2), nn.ReLU(), nn.Conv2d(16, 32, 3, stride=2, padding=1), nn.ReLU(),
        nn.Conv2d(32, 32, 3, stride=2, padding=1), nn.ReLU(), nn.Conv2d(32, 64, 3, stride=2, padding=1), nn.ReLU(),
    ).eval()  # fmt: skip
    ours = nets["gqn"].trunk.conv
    x1 = torch.randn(1000, 1, 32, 32)

    def timed(f) -> float:  # type: ignore[no-untyped-def]
        t0 = time.perf_counter()
        f()
        return time.perf_counter() - t0

    with torch.no_grad():
        for _ in range(3):
            full()
        infer = float(np.median([full() for _ in range(args.repeats)])) * 1e3
        extract = float(np.median([extract_only() for _ in range(args.repeats)])) * 1e3
        ours_ms = float(np.median([timed(lambda: ours(x1)) for _ in range(args.repeats)])) * 1e3
        base_ms = float(np.median([timed(lambda: full_res(x1)) for _ in range(args.repeats)])) * 1e3
    print(
        f"1000 candidates: {infer:.1f} ms (extraction {extract:.1f} ms); trunk {ours_ms:.1f} ms vs full-res {base_ms:.1f} ms",
        flush=True,
    )
    common.emit(
        {
            "train_samples_per_s": rates,
            "infer_ms_1000": round(infer, 2),
            "extract_ms_1000": round(extract, 2),
            "trunk_ms_1000": round(ours_ms, 2),
            "full_res_trunk_ms_1000": round(base_ms, 2),
            "infer_ratio_vs_full_res_trunk": round(ours_ms / base_ms, 3),
            "threads": torch.get_num_threads(),
        }
    )


if __name__ == "__main__":
    main()

"""Where the planner's network time goes: GQN on 1,000 patches, eager PyTorch against ONNX Runtime,
with glibc's default allocator and with freed memory kept (``asmgrasp.models.runtime``).

Runs itself twice as a child process, once calling :func:`keep_freed_memory` and once not (glibc's
settings cannot be undone in a process); in each, at 1 and 2 threads, the shipped GQN runs on the
same random patches ``--repeats`` times, eager PyTorch and its ONNX Runtime session alternately.
Prints per setting the median ms, and, last, one JSON line.

    .venv/bin/python benchmarks/inference_backends.py [--repeats 30]
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # as a script: benchmarks.*

from benchmarks import common


def child(kept: bool, repeats: int) -> dict[str, float]:
    import numpy as np
    import torch

    from asmgrasp.models.io import load_model, shipped_models_dir
    from asmgrasp.models.runtime import Session, keep_freed_memory

    if kept:
        keep_freed_memory()
    net = load_model(shipped_models_dir() / "gqn", "gqn").eval()  # load_model alone: the allocator as it is
    g = torch.Generator().manual_seed(0)
    patch, vector = torch.randn(1000, 1, 32, 32, generator=g) * 0.01, torch.randn(1000, net.config.vector, generator=g) * 0.01
    out = {}
    for threads in (1, 2):
        torch.set_num_threads(threads)
        session = Session(net, None)  # built for this thread count, not cached
        eager, ort = [], []
        with torch.no_grad():
            for _ in range(repeats + 3):
                t0 = time.perf_counter()
                net(patch, vector)
                t1 = time.perf_counter()
                session(patch, vector)
                eager.append(t1 - t0)
                ort.append(time.perf_counter() - t1)
        out[f"eager_{threads}t_ms"] = round(1e3 * float(np.median(eager[3:])), 2)
        out[f"onnxruntime_{threads}t_ms"] = round(1e3 * float(np.median(ort[3:])), 2)
    return out


def main() -> None:
    ap = common.parser(__doc__)
    ap.add_argument("--repeats", type=int, default=30)
    ap.add_argument("--child", choices=("kept", "default"))
    args = ap.parse_args()
    if args.child:
        print(json.dumps(child(args.child == "kept", args.repeats)))
        return
    result = {}
    for mode in ("default", "kept"):
        env = {**os.environ, "OMP_NUM_THREADS": "2"}
        cmd = [sys.executable, __file__, "--child", mode, "--repeats", str(args.repeats)]
        run = subprocess.run(cmd, capture_output=True, text=True, env=env, check=True)
        result[f"{mode}_allocator"] = json.loads(run.stdout.strip().splitlines()[-1])
        print(mode, result[f"{mode}_allocator"], flush=True)
    common.emit(result)


if __name__ == "__main__":
    main()

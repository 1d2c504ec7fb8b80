"""CoACD in a child process, so that the loader can stop it: ``python -m asmgrasp.cad.coacd_worker IN OUT THRESHOLD``.

Reads ``vertices`` and ``faces`` from the .npz ``IN``, writes each hull's vertices to the .npz
``OUT`` (renamed into place when complete, so a stopped run leaves nothing half-written).
"""

from __future__ import annotations

import os
import sys
from typing import Any

import numpy as np


def main(argv: list[str]) -> None:
    import coacd

    src, dst, threshold = argv[0], argv[1], float(argv[2])
    with np.load(src) as npz:
        vertices, faces = np.asarray(npz["vertices"]), np.asarray(npz["faces"])
    coacd.set_log_level("error")
    found = coacd.run_coacd(coacd.Mesh(vertices, faces), threshold=threshold, seed=0)
    tmp = dst + ".part.npz"
    arrays: dict[str, Any] = {f"h{k:04d}": np.asarray(verts, dtype=np.float64) for k, (verts, _faces) in enumerate(found)}
    np.savez(tmp, **arrays)
    os.replace(tmp, dst)


if __name__ == "__main__":
    main(sys.argv[1:])

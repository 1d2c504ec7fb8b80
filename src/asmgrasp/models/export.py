"""ONNX export of the networks, checked against PyTorch, and an ONNX Runtime stand-in for the planner.

``export_onnx(models_dir, out_dir)`` writes ``<name>.onnx`` and ``<name>.json`` (the network's
config) for every network of a models directory (``gqn``, ``gdn``, ``iqn_<family>``), with a
dynamic batch axis, and checks onnxruntime's outputs against PyTorch's on random inputs.
``load_onnx_models(out_dir)`` gives the planner the same interface on ONNX Runtime.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from asmgrasp.errors import InputError
from asmgrasp.models.nets import GraspNet, NetConfig
from asmgrasp.models.train import load_model

NAMES = ("gqn", "gdn", "iqn_bracket", "iqn_gear", "iqn_shape")
OPSET = 17


def _ort() -> Any:
    try:
        import onnxruntime
    except ImportError:
        raise InputError("ONNX needs onnx and onnxruntime: pip install 'asmgrasp[onnx]'") from None
    return onnxruntime


def export_onnx(models_dir: Path | str, out_dir: Path | str, samples: int = 256, seed: int = 0) -> dict[str, Any]:
    """Export and check; returns, per network, the largest absolute difference of the outputs."""
    import warnings

    ort = _ort()
    models_dir, out_dir = Path(models_dir), Path(out_dir)
    names = [n for n in NAMES if (models_dir / n / "model.safetensors").is_file()]
    if "gqn" not in names or "gdn" not in names:
        raise InputError(f"{str(models_dir)!r} is not a models directory (expected gqn/, gdn/ and iqn_<family>/)")
    out_dir.mkdir(parents=True, exist_ok=True)
    report: dict[str, Any] = {}
    g = torch.Generator().manual_seed(seed)
    for name in names:
        net = load_model(models_dir / name)
        c = net.config
        patch = torch.randn(samples, c.in_channels, 32, 32, generator=g) * 0.02
        vector = torch.randn(samples, c.vector, generator=g) * 0.02
        path = out_dir / f"{name}.onnx"
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", DeprecationWarning)
            torch.onnx.export(
                net,
                (patch[:2], vector[:2]),
                str(path),
                input_names=["patch", "vector"],
                output_names=["out"],
                dynamic_axes={"patch": {0: "batch"}, "vector": {0: "batch"}, "out": {0: "batch"}},
                opset_version=OPSET,
                dynamo=False,
            )
        (out_dir / f"{name}.json").write_text(json.dumps({"net": c.to_json(), "opset": OPSET}, indent=1))
        session = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
        got = session.run(None, {"patch": patch.numpy(), "vector": vector.numpy()})[0]
        with torch.no_grad():
            want = net(patch, vector).numpy()
        diff = float(np.abs(got - want).max())
        scale = float(np.abs(want).max()) or 1.0
        if diff > 1e-3 * max(1.0, scale):
            raise InputError(f"ONNX export of {name}: onnxruntime differs from PyTorch by {diff:.3g} (scale {scale:.3g})")
        report[name] = {"max_abs_diff": diff, "output_scale": scale, "file": str(path)}
    return report


@dataclass
class OnnxNet:
    """An ONNX Runtime session with a GraspNet's call signature (tensors in, a tensor out)."""

    config: NetConfig
    session: Any

    def __call__(self, patch: torch.Tensor, vector: torch.Tensor) -> torch.Tensor:
        out = self.session.run(None, {"patch": patch.float().numpy(), "vector": vector.float().numpy()})[0]
        return torch.from_numpy(out)

    def register_forward_hook(self, hook: Any) -> None:  # the planner's tests hook into networks
        raise NotImplementedError


def load_onnx_models(path: Path | str) -> Any:
    """The planner's models from an ONNX export directory."""
    from asmgrasp.planner.cascade import FAMILIES, Models

    ort = _ort()
    root = Path(path)

    def one(name: str) -> OnnxNet:
        cfg = NetConfig.from_json(json.loads((root / f"{name}.json").read_text())["net"])
        return OnnxNet(cfg, ort.InferenceSession(str(root / f"{name}.onnx"), providers=["CPUExecutionProvider"]))

    if not (root / "gqn.onnx").is_file() or not (root / "gdn.onnx").is_file():
        raise InputError(f"{str(root)!r} is not an ONNX export (expected gqn.onnx, gdn.onnx, iqn_<family>.onnx)")
    iqn: dict[str, Any] = {f: one(f"iqn_{f}") for f in FAMILIES if (root / f"iqn_{f}.onnx").is_file()}
    return Models(one("gqn"), one("gdn"), iqn, str(root))  # type: ignore[arg-type]


__all__ = ["GraspNet", "OnnxNet", "export_onnx", "load_onnx_models"]

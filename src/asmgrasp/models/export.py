"""ONNX export of the networks, checked against PyTorch, and an ONNX Runtime stand-in for the planner.

``export_onnx(models_dir, out_dir)`` writes ``<name>.onnx`` and ``<name>.json`` (the network's
config) for every network of a models directory (``gqn``, ``gdn``, ``iqn_<family>``), with a
dynamic batch axis, and checks onnxruntime's outputs against PyTorch's on random inputs.
``load_onnx_models(out_dir)`` gives the planner the same interface on ONNX Runtime.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from asmgrasp.cell import Cell, default_cell
from asmgrasp.errors import InputError
from asmgrasp.models.io import load_model
from asmgrasp.models.nets import GraspNet, NetConfig
from asmgrasp.models.runtime import OPSET, export_bytes


def network_names() -> tuple[str, ...]:
    """The networks a models directory may hold: GQN, GDN and the IQN of each family with a task
    and networks of its own (:func:`asmgrasp.parts.registry.networks_family`)."""
    from asmgrasp.models.io import FAMILIES
    from asmgrasp.parts.registry import networks_family

    return ("gqn", "gdn", *(f"iqn_{f}" for f in FAMILIES if networks_family(f) == f))


def _ort() -> Any:
    try:
        import onnxruntime
    except ImportError:
        raise InputError("ONNX needs onnx and onnxruntime: pip install 'asmgrasp[onnx]'") from None
    return onnxruntime


def export_onnx(models_dir: Path | str, out_dir: Path | str, samples: int = 256, seed: int = 0) -> dict[str, Any]:
    """Export and check; returns, per network, the largest absolute difference of the outputs."""

    ort = _ort()
    models_dir, out_dir = Path(models_dir), Path(out_dir)
    names = [n for n in network_names() if (models_dir / n).is_dir()]
    if "gqn" not in names or "gdn" not in names:
        raise InputError(f"{str(models_dir)!r} is not a models directory (expected gqn/, gdn/ and iqn_<family>/)")
    # every network loads (and so is checked) before anything is written
    nets = {name: load_model(models_dir / name, *_expected(name)) for name in names}
    out_dir.mkdir(parents=True, exist_ok=True)
    report: dict[str, Any] = {}
    g = torch.Generator().manual_seed(seed)
    for name, net in nets.items():
        c = net.config
        patch = torch.randn(samples, c.in_channels, 32, 32, generator=g) * 0.02
        vector = torch.randn(samples, c.vector, generator=g) * 0.02
        path = out_dir / f"{name}.onnx"
        path.write_bytes(export_bytes(net))
        onnx_bytes = path.read_bytes()
        digest = hashlib.sha256(onnx_bytes).hexdigest()
        record = {"net": c.to_json(), "cell": net.cell.record(), "opset": OPSET, ONNX_DIGEST: digest}
        (out_dir / f"{name}.json").write_text(json.dumps(record, indent=1))
        session = ort.InferenceSession(onnx_bytes, providers=["CPUExecutionProvider"])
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
    source: str = ""  # the .onnx file
    cell: Cell = field(default_factory=default_cell)  # the cell the network was trained for

    def __call__(self, patch: torch.Tensor, vector: torch.Tensor) -> torch.Tensor:
        try:
            out = self.session.run(None, {"patch": patch.float().numpy(), "vector": vector.float().numpy()})[0]
        except Exception as exc:  # a model that loaded (its signature checked) and cannot run is damaged
            raise InputError(f"{self.source!r}: ONNX Runtime cannot run it: {_one_line(exc)}") from None
        return torch.from_numpy(out)

    def register_forward_hook(self, hook: Any) -> None:  # the planner's tests hook into networks
        raise NotImplementedError


def load_onnx_models(path: Path | str) -> Any:
    """The planner's models from an ONNX export directory; every file is checked (the config
    against :func:`asmgrasp.models.checks.net_config_from`, the model parsed, its SHA-256 against
    the config's, its inputs and outputs against the config's network): a damaged or missing one
    raises InputError naming it."""
    from asmgrasp.models.io import Models, family_iqns

    ort = _ort()
    root = Path(path)
    if not root.is_dir() or not any((root / f"{n}{s}").is_file() for n in ("gqn", "gdn") for s in (".onnx", ".json")):
        raise InputError(f"{str(root)!r} is not an ONNX export (expected gqn.onnx, gdn.onnx, iqn_<family>.onnx)")
    iqn = family_iqns(lambda f: _load_onnx(ort, root, f"iqn_{f}"), lambda f: _present(root, f"iqn_{f}"))
    return Models(_load_onnx(ort, root, "gqn"), _load_onnx(ort, root, "gdn"), iqn, str(root))  # type: ignore[arg-type]


#: The key of an exported network's JSON that holds the SHA-256 of its .onnx file.
ONNX_DIGEST = "onnx_sha256"
MAX_ONNX_FILE = 2**30


def _onnx() -> Any:
    """The onnx package (its parser and checker), or None where only onnxruntime is installed."""
    try:
        import onnx
    except ImportError:
        return None
    return onnx


def _expected(name: str) -> tuple[str, str | None]:
    """The kind and family of the network a models directory keeps under ``name``."""
    return ("iqn", name[len("iqn_") :]) if name.startswith("iqn_") else (name, None)


def _present(root: Path, name: str) -> bool:
    return (root / f"{name}.onnx").exists() or (root / f"{name}.json").exists()


def _load_onnx(ort: Any, root: Path, name: str) -> OnnxNet:
    from asmgrasp.models.checks import expect_network, net_config_from
    from asmgrasp.models.files import read_json_object

    cfg_file, model_file = root / f"{name}.json", root / f"{name}.onnx"
    for f in (cfg_file, model_file):
        if not f.is_file():
            raise InputError(f"{str(f)!r} is missing from the ONNX export {str(root)!r}")
    config = read_json_object(cfg_file)
    if "net" not in config:
        raise InputError(f'{str(cfg_file)!r} lacks "net" (the network\'s configuration)')
    cfg = net_config_from(config["net"], cfg_file)
    expect_network(cfg, *_expected(name), cfg_file)
    try:
        if model_file.stat().st_size > MAX_ONNX_FILE:
            raise InputError(f"{str(model_file)!r} is {model_file.stat().st_size} bytes, more than a network's {MAX_ONNX_FILE}")
        data = model_file.read_bytes()
    except OSError as exc:
        raise InputError(f"cannot read {str(model_file)!r}: {_one_line(exc.strerror or exc)}") from None
    if not data:
        raise InputError(f"{str(model_file)!r} is damaged: an empty file, not an ONNX model")
    try:
        onnx = _onnx()
        if onnx is not None:
            onnx.checker.check_model(onnx.load_from_string(data))
        session = ort.InferenceSession(data, providers=["CPUExecutionProvider"])
    except Exception as exc:  # protobuf, checker and onnxruntime errors alike: the file's fault
        raise InputError(f"{str(model_file)!r} is not a valid ONNX model: {_one_line(exc)}") from None
    want = config.get(ONNX_DIGEST)  # it parses: this catches a changed byte anywhere
    if want is not None and want != hashlib.sha256(data).hexdigest():
        raise InputError(
            f"{str(model_file)!r} is damaged or changed: its SHA-256 is not the {ONNX_DIGEST} that {str(cfg_file)!r} records"
        )
    _check_signature(session, cfg, model_file, cfg_file)
    from asmgrasp.models.io import recorded_cell

    return OnnxNet(cfg, session, str(model_file), recorded_cell(config.get("cell"), cfg_file))


def _check_signature(session: Any, cfg: NetConfig, model_file: Path, cfg_file: Path) -> None:
    """InputError unless the session reads (batch, C, 32, 32) patches and (batch, V) vectors and
    gives (batch, outputs), as the network of ``cfg``."""
    want = {"patch": [cfg.in_channels, 32, 32], "vector": [cfg.vector]}
    got = {i.name: list(i.shape)[1:] for i in session.get_inputs()}
    outputs = [list(o.shape)[1:] for o in session.get_outputs()]
    prefix = f"{str(model_file)!r} does not fit the network of {str(cfg_file)!r}"
    if set(got) != set(want):
        raise InputError(f"{prefix}: its inputs are {', '.join(sorted(got)) or 'none'}, expected patch and vector")
    for key, dims in want.items():
        if got[key] != dims:
            raise InputError(f"{prefix}: its {key} input is {_shape(got[key])} per example, the config's {_shape(dims)}")
    if len(outputs) != 1 or outputs[0] != [cfg.outputs]:
        raise InputError(
            f"{prefix}: its outputs are {', '.join(_shape(o) for o in outputs) or 'none'} per example, the config's {cfg.outputs}"
        )


def _shape(dims: list[Any]) -> str:
    return "x".join(map(str, dims)) or "a scalar"


def _one_line(text: object, limit: int = 300) -> str:
    line = " ".join(str(text).split())
    return line if len(line) <= limit else line[: limit - 3] + "..."


__all__ = ["GraspNet", "OnnxNet", "export_onnx", "load_onnx_models"]

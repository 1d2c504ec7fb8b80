"""Model files: a network saved as ``model.safetensors`` beside ``config.json``, and read back
with every file checked before use (nothing is unpickled; a damaged file raises InputError naming
it); and a models directory (GQN, GDN and an IQN per family). Training, the planner, ONNX export
and the service all load networks through here.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Callable
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
import torch
from safetensors.torch import save_file

from asmgrasp.cell import Cell, cell_from_record
from asmgrasp.errors import InputError
from asmgrasp.models.checks import check_weights_fit, expect_network, net_config_from
from asmgrasp.models.files import json_default, one_line, read_bytes, read_json_object
from asmgrasp.models.nets import GraspNet
from asmgrasp.models.tensors import load_tensors, safetensors_header
from asmgrasp.parts.registry import networks_family
from asmgrasp.registry import LiveNames
from asmgrasp.tasks import families

MODEL_FORMAT = "asmgrasp-model"
MODEL_VERSION = 1
#: The families a models directory holds an IQN for (those with a task: :func:`asmgrasp.tasks.families`,
#: read at each use); a family that reads another's networks reads that one's (:func:`family_iqns`).
FAMILIES = LiveNames(families)
#: The key of config.json that holds the SHA-256 of model.safetensors (models saved since it exists).
WEIGHTS_DIGEST = "weights_sha256"


# --- saving and loading --------------------------------------------------------------------------------


def save_model(net: GraspNet, out: Path, extra: dict[str, Any]) -> None:
    """``model.safetensors`` and ``config.json`` (the network, ``extra``, and the weights' SHA-256,
    which :func:`load_model` checks: a damaged byte anywhere in the weights is caught)."""
    out.mkdir(parents=True, exist_ok=True)
    state = {k: v.detach().contiguous().clone() for k, v in net.state_dict().items()}
    save_file(state, str(out / "model.safetensors"))
    digest = hashlib.sha256((out / "model.safetensors").read_bytes()).hexdigest()
    config = {"format": MODEL_FORMAT, "version": MODEL_VERSION, "net": net.config.to_json(), **extra, WEIGHTS_DIGEST: digest}
    (out / "config.json").write_text(json.dumps(config, indent=1, default=json_default))


def load_model(path: Path | str, kind: str | None = None, family: str | None = None) -> GraspNet:
    """A saved network (``model.safetensors`` + ``config.json``); nothing is unpickled. Every file
    is checked before use (:func:`~asmgrasp.models.files.read_json_object`,
    :func:`~asmgrasp.models.tensors.safetensors_header`, the weights against
    the config's network): a damaged one raises InputError naming it. ``kind`` (and ``family``):
    the network expected (else any)."""
    path = Path(path)
    cfg_file, weights = path / "config.json", path / "model.safetensors"
    expected = "expected config.json and model.safetensors"
    if not path.is_dir():
        raise InputError(f"{str(path)!r} is not a model directory ({expected})")
    missing = [f for f in (cfg_file, weights) if not f.is_file()]
    if missing:
        raise InputError(f"{str(missing[0])!r} is missing: {str(path)!r} is not a model directory ({expected})")
    config = read_json_object(cfg_file)
    if config.get("format") != MODEL_FORMAT or config.get("version") != MODEL_VERSION:
        got = f"{config.get('format')!r} v{config.get('version')!r}"
        raise InputError(f"{str(cfg_file)!r}: model format {got}; expected {MODEL_FORMAT} v{MODEL_VERSION}")
    if "net" not in config:
        raise InputError(f'{str(cfg_file)!r} lacks "net" (the network\'s configuration)')
    net_config = net_config_from(config["net"], cfg_file)
    expect_network(net_config, kind, family, cfg_file)
    data = read_bytes(weights)
    header = safetensors_header(data, weights)
    net = check_weights_fit(net_config, header, weights, cfg_file).to_empty(device="cpu")
    want = config.get(WEIGHTS_DIGEST)  # the layout is sound: this catches a changed byte anywhere
    if want is not None and want != hashlib.sha256(data).hexdigest():
        raise InputError(
            f"{str(weights)!r} is damaged or changed: its SHA-256 is not the {WEIGHTS_DIGEST} that {str(cfg_file)!r} records"
        )
    state = load_tensors(data, weights)
    # float32 weights (all a trained network has) cover the data: one look at the whole of it
    start = 8 + int.from_bytes(data[:8], "little")
    if not all(dtype == "F32" for dtype, _ in header.values()) or not np.isfinite(np.frombuffer(data, "<f4", offset=start)).all():
        for name, value in state.items():
            if not bool(torch.isfinite(value).all()):
                raise InputError(f"{str(weights)!r} is damaged: tensor {name!r} holds NaN or infinite values")
    try:
        net.load_state_dict(flush_tiny(state))
    except RuntimeError as exc:  # checked above; kept so that no other failure escapes as a traceback
        raise InputError(
            f"the weights in {str(weights)!r} do not fit the network of {str(cfg_file)!r}: {one_line(exc)}"
        ) from None
    net.eval()
    net.cell = recorded_cell(config.get("cell"), cfg_file)
    return net


def recorded_cell(record: Any, path: Path) -> Cell:
    """The cell a model's config records (``cell``: :meth:`asmgrasp.cell.Cell.record`), checked;
    without one (a model saved before cells existed) the default cell."""
    from asmgrasp.errors import ConfigError

    try:
        return cell_from_record(record)
    except (ConfigError, InputError) as exc:
        raise InputError(f'{str(path)!r}: "cell" is not a cell: {one_line(exc)}') from None


#: Weights smaller than this are zero when a model loads (see :func:`flush_tiny`).
TINY_WEIGHT = 1e-30


def flush_tiny(state: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    """Weights of magnitude below :data:`TINY_WEIGHT` set to zero. Weight decay shrinks the weights
    that no gradient reaches towards the denormal range, where every multiplication costs a CPU
    many cycles (the medium run's GQN: a thousand patches took 240 ms instead of 25 ms on two
    threads); their contribution is far below float32's resolution, so the outputs do not change
    (tested bit for bit)."""
    out = {}
    for k, v in state.items():
        out[k] = torch.where(v.abs() < TINY_WEIGHT, torch.zeros_like(v), v) if v.is_floating_point() else v
    return out


# --- a models directory ---------------------------------------------------------------------------


@dataclass
class Models:
    gqn: GraspNet
    gdn: GraspNet
    iqn: dict[str, GraspNet] = field(default_factory=dict)
    source: str = ""

    @property
    def cell(self) -> Cell:
        """The cell the networks were trained for (one gripper geometry: :func:`load_models` checks)."""
        return self.gqn.cell

    @property
    def patch_span(self) -> float:
        """The side of the patches the networks read, m (their gripper's)."""
        return self.gqn.cell.gripper.patch_span


def shipped_models_dir(cell: Cell | None = None) -> Path:
    """The shipped networks: the default cell's (the Franka Hand's) at the top, another gripper's
    in a folder named after its preset (``shipped_models/robotiq_2f85/``). ``cell``: the shipped
    networks trained for its gripper geometry, where there are any (else the default ones)."""
    root = Path(str(resources.files("asmgrasp") / "shipped_models"))
    if cell is None:
        return root
    for sub in sorted(p for p in root.iterdir() if (p / "gqn" / "config.json").is_file()):
        record = read_json_object(sub / "gqn" / "config.json").get("cell") or {}
        if record.get("gripper_digest") == cell.gripper.digest():
            return sub
    return root


def is_shipped(source: str | Path | None) -> bool:
    """Whether networks loaded from ``source`` are shipped ones (the default cell's or another
    gripper's folder under :func:`shipped_models_dir`)."""
    if not source:
        return False
    root, where = shipped_models_dir(), Path(source)
    return where == root or root in where.parents


def load_models(path: Path | str | None = None, cell: Cell | None = None) -> Models:
    """Models from a directory holding ``gqn/``, ``gdn/`` and ``iqn_<family>/`` (default: the shipped
    ones, those for ``cell``'s gripper where there are any: :func:`shipped_models_dir`)."""
    from asmgrasp.models.runtime import compile_for_inference, keep_freed_memory

    keep_freed_memory()  # a planner's process: its passes reuse the buffers of the last
    root = Path(path) if path is not None else shipped_models_dir(cell)
    if not (root / "gqn").is_dir() or not (root / "gdn").is_dir():
        raise InputError(f"{str(root)!r} is not a models directory (expected gqn/, gdn/ and iqn_<family>/)")
    iqn = family_iqns(lambda f: load_model(root / f"iqn_{f}", "iqn", f), lambda f: (root / f"iqn_{f}").is_dir())
    models = Models(load_model(root / "gqn", "gqn"), load_model(root / "gdn", "gdn"), iqn, str(root))
    own = {networks_family(f): n for f, n in iqn.items()}  # each network once
    for net in (models.gqn, models.gdn, *own.values()):
        compile_for_inference(net)  # planning runs them on ONNX Runtime (built on first use)
    gqn = models.gqn.cell.gripper
    for name, net in (("gdn", models.gdn), *((f"iqn_{f}", n) for f, n in own.items())):
        if net.cell.gripper.digest() != gqn.digest():
            raise InputError(
                f"{str(root / name)!r} was trained for the {net.cell.gripper.name} (gripper {net.cell.gripper.digest()}), "
                f"but gqn/ for the {gqn.name} (gripper {gqn.digest()}): one models directory holds one gripper's networks"
            )
    return models


def family_iqns(load: Callable[[str], Any], present: Callable[[str], bool]) -> dict[str, Any]:
    """The IQN of each family of :data:`FAMILIES` that has one: ``load(name)`` of the family whose
    networks it reads (itself, or its record's ``reads``), each loaded once; ``present(name)``:
    whether the directory holds that one."""
    loaded: dict[str, Any] = {}
    out = {}
    for f in FAMILIES:
        own = networks_family(f)
        if own not in loaded and present(own):
            loaded[own] = load(own)
        if own in loaded:
            out[f] = loaded[own]
    return out

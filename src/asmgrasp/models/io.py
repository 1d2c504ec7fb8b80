"""Model files: a network saved as ``model.safetensors`` beside ``config.json``, and read back
with every file checked before use (nothing is unpickled; a damaged file raises InputError naming
it). Training, the planner, ONNX export and the service all load networks through here.
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
import torch
from safetensors.torch import save_file

from asmgrasp.cell import Cell, cell_from_record
from asmgrasp.errors import InputError
from asmgrasp.models.nets import GraspNet, NetConfig
from asmgrasp.tasks import families

MODEL_FORMAT = "asmgrasp-model"
MODEL_VERSION = 1
#: The families a models directory holds an IQN for (one per task).
FAMILIES = families()


# --- saving and loading --------------------------------------------------------------------------------


def save_model(net: GraspNet, out: Path, extra: dict[str, Any]) -> None:
    """``model.safetensors`` and ``config.json`` (the network, ``extra``, and the weights' SHA-256,
    which :func:`load_model` checks: a damaged byte anywhere in the weights is caught)."""
    out.mkdir(parents=True, exist_ok=True)
    state = {k: v.detach().contiguous().clone() for k, v in net.state_dict().items()}
    save_file(state, str(out / "model.safetensors"))
    digest = hashlib.sha256((out / "model.safetensors").read_bytes()).hexdigest()
    config = {"format": MODEL_FORMAT, "version": MODEL_VERSION, "net": net.config.to_json(), **extra, WEIGHTS_DIGEST: digest}
    (out / "config.json").write_text(json.dumps(config, indent=1, default=_json_default))


def load_model(path: Path | str, kind: str | None = None, family: str | None = None) -> GraspNet:
    """A saved network (``model.safetensors`` + ``config.json``); nothing is unpickled. Every file
    is checked before use (:func:`read_json_object`, :func:`read_safetensors`, the weights against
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
    data = _read_bytes(weights)
    header = safetensors_header(data, weights)
    net = check_weights_fit(net_config, header, weights, cfg_file).to_empty(device="cpu")
    want = config.get(WEIGHTS_DIGEST)  # the layout is sound: this catches a changed byte anywhere
    if want is not None and want != hashlib.sha256(data).hexdigest():
        raise InputError(
            f"{str(weights)!r} is damaged or changed: its SHA-256 is not the {WEIGHTS_DIGEST} that {str(cfg_file)!r} records"
        )
    state = _load_tensors(data, weights)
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
            f"the weights in {str(weights)!r} do not fit the network of {str(cfg_file)!r}: {_one_line(exc)}"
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
        raise InputError(f'{str(path)!r}: "cell" is not a cell: {_one_line(exc)}') from None


# --- checked reading of model files ------------------------------------------------------------------

#: The key of config.json that holds the SHA-256 of model.safetensors (models saved since it exists).
WEIGHTS_DIGEST = "weights_sha256"
#: Bytes per element of the safetensors dtypes; the weights of a network are floating-point.
SAFETENSORS_DTYPES = {
    "F64": 8, "F32": 4, "F16": 2, "BF16": 2,
    "I64": 8, "I32": 4, "I16": 2, "I8": 1, "U64": 8, "U32": 4, "U16": 2, "U8": 1, "BOOL": 1,
}  # fmt: skip
FLOAT_DTYPES = ("F64", "F32", "F16", "BF16")
MAX_SAFETENSORS_HEADER = 100_000_000  # the safetensors library's own limit
MAX_JSON_FILE = 16 * 2**20  # a model's config.json is a few kB
_NET_INTS = ("in_channels", "vector", "outputs", "width", "hidden")
_NET_BOOLS = ("uncertainty", "context", "spread")


_JSON_TYPES = {list: "list", str: "string", int: "number", float: "number", bool: "boolean", type(None): "null"}


def _a(kind: str) -> str:
    """``gqn`` -> ``a GQN``, ``iqn`` -> ``an IQN``."""
    return f"{'an' if kind[0] in 'aeiou' else 'a'} {kind.upper()}"


def _one_line(text: object, limit: int = 300) -> str:
    """An exception's text on one line (messages are one line), at most ``limit`` characters."""
    line = " ".join(str(text).split())
    return line if len(line) <= limit else line[: limit - 3] + "..."


def _read_bytes(path: Path, limit: int | None = None) -> bytes:
    from asmgrasp.io import check_regular_file

    check_regular_file(path, "model file")
    try:
        if limit is not None and path.stat().st_size > limit:
            raise InputError(f"{str(path)!r} is {path.stat().st_size} bytes, more than a model file's {limit}")
        return path.read_bytes()
    except FileNotFoundError:
        raise InputError(f"{str(path)!r} is missing") from None
    except OSError as exc:
        raise InputError(f"cannot read {str(path)!r}: {_one_line(exc.strerror or exc)}") from None


def read_json_object(path: Path) -> dict[str, Any]:
    """A JSON file that must hold an object (a model's or an ONNX export's config)."""
    data = _read_bytes(path, MAX_JSON_FILE)
    try:
        value = json.loads(data.decode("utf-8"))
    except UnicodeDecodeError:
        raise InputError(f"{str(path)!r} is damaged: not UTF-8 text") from None
    except json.JSONDecodeError as exc:
        what = "empty" if not data.strip() else f"{exc.msg} (line {exc.lineno} column {exc.colno})"
        raise InputError(f"{str(path)!r} is not valid JSON: {what}") from None
    except RecursionError:
        raise InputError(f"{str(path)!r} is not valid JSON: nested too deeply") from None
    if not isinstance(value, dict):
        raise InputError(f"{str(path)!r} holds a JSON {_JSON_TYPES.get(type(value), 'value')}, expected an object")
    return value


def net_config_from(data: Any, path: Path) -> NetConfig:
    """A config file's ``net`` entry as a NetConfig, checked: known keys of the right types, and
    the layout (input channels, vector, outputs) :meth:`NetConfig.for_kind` gives its flags."""
    from dataclasses import fields

    from asmgrasp.models.nets import THRESHOLDS

    def bad(what: str) -> InputError:
        return InputError(f"{str(path)!r}: {what}")

    if not isinstance(data, dict):
        raise bad(f'"net" must be an object, got {type(data).__name__}')
    known = {f.name for f in fields(NetConfig)}
    unknown = sorted(set(data) - known)
    if unknown:
        raise bad(f'"net" has unknown keys {", ".join(map(repr, unknown))}')
    kind = data.get("kind")
    if kind not in ("gqn", "gdn", "iqn"):
        raise bad(f'"net.kind" must be gqn, gdn or iqn, got {kind!r}')
    for key in _NET_INTS:
        value = data.get(key, 1)
        if isinstance(value, bool) or not isinstance(value, int) or not 1 <= value <= 2**16:
            raise bad(f'"net.{key}" must be an integer in [1, 65536], got {value!r}')
    for key in _NET_BOOLS:
        if not isinstance(data.get(key, False), bool):
            raise bad(f'"net.{key}" must be true or false, got {data[key]!r}')
    family = data.get("family")
    if family is not None and family not in THRESHOLDS:
        raise bad(f'"net.family" must be null or one of {", ".join(THRESHOLDS)}, got {family!r}')
    thresholds = data.get("thresholds", [])
    if not isinstance(thresholds, list) or not all(
        isinstance(t, (int, float)) and not isinstance(t, bool) and math.isfinite(t) for t in thresholds
    ):
        raise bad(f'"net.thresholds" must be a list of numbers, got {thresholds!r}')
    if not isinstance(data.get("extra", {}), dict):
        raise bad(f'"net.extra" must be an object, got {data["extra"]!r}')
    try:
        config = NetConfig.from_json(data)
        want = NetConfig.for_kind(kind, family, config.uncertainty, config.context, config.spread)
    except (TypeError, ValueError) as exc:
        raise bad(f'"net" is not a network configuration: {_one_line(exc)}') from None
    # an IQN adapted to a user's assembly (asmgrasp adapt) has that task's thresholds, as many outputs
    keys = ("in_channels", "vector") if kind == "iqn" else ("in_channels", "vector", "outputs")
    for key in keys:
        if getattr(config, key) != getattr(want, key):
            raise bad(f'"net.{key}" is {getattr(config, key)}, but {_a(kind)} with these settings has {getattr(want, key)}')
    if kind == "iqn" and len(config.thresholds) != config.outputs:
        raise bad(f'"net.thresholds" has {len(config.thresholds)} thresholds for {config.outputs} outputs')
    return config


def expect_network(config: NetConfig, kind: str | None, family: str | None, path: Path) -> None:
    """InputError unless ``config`` is the ``kind`` (and ``family``) of network expected."""
    if kind is not None and config.kind != kind:
        raise InputError(f"{str(path)!r} holds a {config.kind.upper()}, expected a {kind.upper()}")
    if family is not None and config.family != family:
        raise InputError(f"{str(path)!r} holds the {config.kind.upper()} of {config.family!r}, expected {family!r}'s")


def safetensors_header(data: bytes, path: Path, floats: bool = True) -> dict[str, tuple[str, tuple[int, ...]]]:
    """Each tensor's (dtype, shape) from a safetensors file's bytes, after checking the layout: an
    8-byte little-endian header length, a JSON header that fits in the file, and tensors whose
    data_offsets lie in the data, match dtype x shape and cover it without gaps or overlaps.
    ``floats``: every tensor must be floating-point (a network's weights)."""

    def bad(what: str) -> InputError:
        return InputError(f"{str(path)!r} is damaged: {what}")

    if len(data) < 8:
        raise bad(
            f"{len(data)} byte{'' if len(data) == 1 else 's'}, too short for a safetensors file (an 8-byte header length first)"
        )
    size = int.from_bytes(data[:8], "little")
    if size > len(data) - 8:
        why = "truncated?" if size <= MAX_SAFETENSORS_HEADER else "not safetensors, or its first bytes are damaged"
        raise bad(f"its header length claims {size} bytes, but only {len(data) - 8} follow it ({why})")
    if size > MAX_SAFETENSORS_HEADER:
        raise bad(f"its header length claims {size} bytes, more than safetensors allows ({MAX_SAFETENSORS_HEADER})")
    try:
        header = json.loads(data[8 : 8 + size].decode("utf-8"))
    except UnicodeDecodeError as exc:
        raise bad(f"its header is not JSON (not UTF-8 at byte {8 + exc.start})") from None
    except json.JSONDecodeError as exc:
        raise bad(f"its header is not JSON ({exc.msg} at byte {8 + exc.pos})") from None
    except RecursionError:
        raise bad("its header is not JSON (nested too deeply)") from None
    if not isinstance(header, dict) or not data[8:9] == b"{":
        raise bad("its header is not a JSON object")
    room = len(data) - 8 - size
    out: dict[str, tuple[str, tuple[int, ...]]] = {}
    spans: list[tuple[int, int, str]] = []
    for name, entry in header.items():
        if name == "__metadata__":
            if not isinstance(entry, dict) or not all(isinstance(v, str) for v in entry.values()):
                raise bad("its __metadata__ is not an object of strings")
            continue
        if not isinstance(entry, dict) or set(entry) != {"dtype", "shape", "data_offsets"}:
            raise bad(f"tensor {name!r} is not described by dtype, shape and data_offsets")
        dtype, shape, offsets = entry["dtype"], entry["shape"], entry["data_offsets"]
        if dtype not in SAFETENSORS_DTYPES or (floats and dtype not in FLOAT_DTYPES):
            allowed = " or ".join(FLOAT_DTYPES if floats else SAFETENSORS_DTYPES)
            raise bad(f"tensor {name!r} has dtype {dtype!r}, expected {allowed}")
        if not isinstance(shape, list) or not all(isinstance(d, int) and not isinstance(d, bool) and d >= 0 for d in shape):
            raise bad(f"tensor {name!r} has shape {shape!r}, expected a list of sizes")
        if (
            not isinstance(offsets, list)
            or len(offsets) != 2
            or not all(isinstance(o, int) and not isinstance(o, bool) for o in offsets)
            or not 0 <= offsets[0] <= offsets[1]
        ):
            raise bad(f"tensor {name!r} has data_offsets {offsets!r}, expected [begin, end]")
        begin, end = offsets
        if end > room:
            raise bad(f"tensor {name!r} ends at byte {end} of the data, which has {room} bytes (truncated?)")
        nbytes = SAFETENSORS_DTYPES[dtype] * math.prod(shape)
        if end - begin != nbytes:
            raise bad(f"tensor {name!r} has {end - begin} bytes, but {dtype} {shape} needs {nbytes}")
        spans.append((begin, end, name))
        out[name] = (dtype, tuple(shape))
    at = 0
    for begin, end, name in sorted(spans):
        if begin != at:
            raise bad(f"tensor {name!r} starts at byte {begin} of the data, expected {at} (a gap or an overlap)")
        at = end
    if at != room:
        raise bad(f"{room - at} bytes follow its last tensor")
    return out


def _load_tensors(data: bytes, path: Path) -> dict[str, torch.Tensor]:
    from safetensors.torch import load

    try:
        return load(data)
    except Exception as exc:  # a failure the checks above missed: still the file's fault
        raise InputError(f"{str(path)!r} is damaged: {_one_line(exc)}") from None


def read_safetensors(path: Path, floats: bool = True) -> dict[str, torch.Tensor]:
    """The tensors of a safetensors file, checked first (:func:`safetensors_header`)."""
    data = _read_bytes(path)
    safetensors_header(data, path, floats)
    return _load_tensors(data, path)


def check_weights_fit(
    config: NetConfig, header: dict[str, tuple[str, tuple[int, ...]]], weights: Path, cfg_file: Path
) -> GraspNet:
    """The network of ``config`` on the meta device (nothing allocated), after checking that the
    weights' names and shapes are its: InputError naming both files if not."""
    try:
        with torch.device("meta"):
            meta = GraspNet(config)
        want = {k: tuple(v.shape) for k, v in meta.state_dict().items()}
    except (RuntimeError, ValueError) as exc:
        raise InputError(f"{str(cfg_file)!r}: its network cannot be built: {_one_line(exc)}") from None
    prefix = f"the weights in {str(weights)!r} do not fit the network of {str(cfg_file)!r}"
    lacking = [k for k in want if k not in header]
    if lacking:
        raise InputError(f"{prefix}: they lack {', '.join(lacking[:3])}{' ...' if len(lacking) > 3 else ''}")
    extra = [k for k in header if k not in want]
    if extra:
        raise InputError(f"{prefix}: they hold {', '.join(extra[:3])}{' ...' if len(extra) > 3 else ''}, which it has not")
    for k, shape in want.items():
        got = header[k][1]
        if got != shape:
            raise InputError(f"{prefix}: {k} is {_dims(got)} in the weights, {_dims(shape)} by the config")
    return meta


def _dims(shape: tuple[int, ...]) -> str:
    return "x".join(map(str, shape)) or "a scalar"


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


def _json_default(value: Any) -> Any:
    if isinstance(value, (np.floating, np.integer)):
        return value.item()
    return str(value)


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


def load_models(path: Path | str | None = None, cell: Cell | None = None) -> Models:
    """Models from a directory holding ``gqn/``, ``gdn/`` and ``iqn_<family>/`` (default: the shipped
    ones, those for ``cell``'s gripper where there are any: :func:`shipped_models_dir`)."""
    from asmgrasp.models.runtime import compile_for_inference, keep_freed_memory

    keep_freed_memory()  # a planner's process: its passes reuse the buffers of the last
    root = Path(path) if path is not None else shipped_models_dir(cell)
    if not (root / "gqn").is_dir() or not (root / "gdn").is_dir():
        raise InputError(f"{str(root)!r} is not a models directory (expected gqn/, gdn/ and iqn_<family>/)")
    iqn = {f: load_model(root / f"iqn_{f}", "iqn", f) for f in FAMILIES if (root / f"iqn_{f}").is_dir()}
    models = Models(load_model(root / "gqn", "gqn"), load_model(root / "gdn", "gdn"), iqn, str(root))
    for net in (models.gqn, models.gdn, *iqn.values()):
        compile_for_inference(net)  # planning runs them on ONNX Runtime (built on first use)
    gqn = models.gqn.cell.gripper
    for name, net in (("gdn", models.gdn), *((f"iqn_{f}", n) for f, n in iqn.items())):
        if net.cell.gripper.digest() != gqn.digest():
            raise InputError(
                f"{str(root / name)!r} was trained for the {net.cell.gripper.name} (gripper {net.cell.gripper.digest()}), "
                f"but gqn/ for the {gqn.name} (gripper {gqn.digest()}): one models directory holds one gripper's networks"
            )
    return models

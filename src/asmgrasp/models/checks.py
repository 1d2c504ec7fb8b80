"""A model file's network checked: config.json's ``net`` entry (known keys of the right types, the
layout its flags give), the kind of network expected, and the weights' names and shapes against
it, each failure an InputError naming the file."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import torch

from asmgrasp.config import is_integer_in
from asmgrasp.errors import InputError
from asmgrasp.models.files import one_line
from asmgrasp.models.nets import GraspNet, NetConfig

_NET_INTS = ("in_channels", "vector", "outputs", "width", "hidden")
_NET_BOOLS = ("uncertainty", "context", "spread")


def _a(kind: str) -> str:
    """``gqn`` -> ``a GQN``, ``iqn`` -> ``an IQN``."""
    return f"{'an' if kind[0] in 'aeiou' else 'a'} {kind.upper()}"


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
        if not is_integer_in(value, 1, 2**16):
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
        raise bad(f'"net" is not a network configuration: {one_line(exc)}') from None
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
        raise InputError(f"{str(cfg_file)!r}: its network cannot be built: {one_line(exc)}") from None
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

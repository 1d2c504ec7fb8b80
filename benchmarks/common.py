"""What the benchmark scripts share, written once: their common command-line arguments, an
evaluation's ``EvalConfig`` made from them, the families and their task metrics, a variant's summary
row, and the convention that a benchmark prints one JSON line last.

A script runs as a plain path (``.venv/bin/python benchmarks/x.py``) and imports as ``benchmarks.x``;
run as a path, its first lines put the repository on ``sys.path`` so that ``benchmarks.*`` (and
``tests.*``) import::

    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run as a script: the repository
    from benchmarks import common
"""

from __future__ import annotations

import argparse
import json
import math
import os
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
FAMILIES = ("bracket", "gear", "shape")
#: The evaluation's summary key of each family's task metric.
TASK_METRIC = {"bracket": "error_mm_mean", "gear": "best_peg_mean", "shape": "best_slot_mean"}

#: The common arguments: name -> (type, help). A flag is the name with dashes (``--verify-draws``).
ARGUMENTS: dict[str, tuple[type, str]] = {
    "parts": (int, "novel parts per family"),
    "trials": (int, "placements (trials) per part"),
    "seed": (int, "the seed"),
    "candidates": (int, "grasp candidates per plan"),
    "verify": (int, "K: the cascade's best grasps checked in simulation"),
    "verify_draws": (int, "M: independent draws of the unknowns per checked grasp"),
    "verify_robust": (str, "how the verification ranks: mean, quantile or widened"),
    "floor_draws": (int, "extra draws of each chosen grasp"),
    "oracle_candidates": (int, "K: the candidates the oracles simulate"),
    "oracle_pool": (str, "the oracles' K: GQN's first K survivors or candidates"),
    "cell": (str, "the robot cell (a preset's name or a TOML file)"),
    "models": (str, "a models directory (default: the shipped models)"),
    "families": (str, "comma-separated families"),
    "workers": (int, "worker processes (0: one per core)"),
    "out": (str, "where the results go"),
}


def cores() -> int:
    """This machine's cores (a ``--workers`` default)."""
    return os.cpu_count() or 1


def parser(doc: str | None) -> argparse.ArgumentParser:
    """A benchmark's parser, described by its docstring's first paragraph."""
    return argparse.ArgumentParser(description=(doc or "").split("\n\n")[0] or None)


def add(ap: argparse.ArgumentParser, **defaults: Any) -> argparse.ArgumentParser:
    """The common arguments named (:data:`ARGUMENTS`), in the order given, each with its default,
    or with ``(default, help)`` where the script says more than the common help."""
    for name, default in defaults.items():
        kind, text = ARGUMENTS[name]
        if isinstance(default, tuple):
            default, text = default
        if "default" not in text and default not in (None, ""):
            text = f"{text} (default {default})"
        ap.add_argument("--" + name.replace("_", "-"), type=kind, default=default, help=text)
    return ap


def eval_part(family: str, seed: int, index: int) -> Any:
    """Novel part ``index`` of ``family`` as the evaluation of seed ``seed`` generates it (generator
    seed ``EVAL_SEED_BASE + seed``: never one the shipped networks were trained on)."""
    from asmgrasp.parts import FAMILIES as PART_FAMILIES
    from asmgrasp.parts import generate_part
    from asmgrasp.parts.registry import EVAL_SEED_BASE

    return generate_part(PART_FAMILIES[family], EVAL_SEED_BASE + seed, index)


def families(args: argparse.Namespace) -> list[str]:
    """The families ``--families`` names."""
    return str(args.families).split(",")


def eval_config(args: argparse.Namespace, family: str, *names: str, **fields: Any) -> Any:
    """``EvalConfig(family, args.parts, args.trials, args.seed, ...)``: with the fields ``names`` taken
    from the command line's arguments of the same names, and ``fields`` as given."""
    from asmgrasp.pipeline.config import EvalConfig

    return EvalConfig(family, args.parts, args.trials, args.seed, **{n: getattr(args, n) for n in names}, **fields)


#: How a variant's summary row writes a field of the evaluation's variant.
ROW_FIELDS: dict[str, Any] = {
    "n": lambda v: v["n"],
    "measure_mean": lambda v: round(v["measure_mean"], 3),
    "rmse_mm": lambda v: round(v["rmse_mm"], 2),
    "floor_rmse_mm": lambda v: round(v.get("floor_rmse_mm", math.nan), 2),
}


def variant_row(v: dict[str, Any], metric: str, *more: str) -> dict[str, Any]:
    """A variant of an evaluation's summary as a benchmark reports it: its lift rate, its task
    metric and the metric's interval (3 decimals), then the fields ``more`` (:data:`ROW_FIELDS`)."""
    row = {
        "lift_rate": round(v["lift_rate"], 3),
        "metric": round(v[metric], 3),
        "metric_ci": [round(x, 3) for x in v[metric + "_ci"]],
    }
    row.update({k: ROW_FIELDS[k](v) for k in more})
    return row


def read_rows(path: Path) -> dict[tuple[Any, ...], dict[str, Any]]:
    """An evaluation's ``trials.jsonl`` (``path``: the file) by (variant, part, trial), for pairing."""
    out = {}
    for line in path.read_text().splitlines():
        r = json.loads(line)
        out[(r["variant"], r["part"], r["trial"])] = r
    return out


def emit(result: Any) -> None:
    """The benchmark's result: one JSON line, the last it prints."""
    print(json.dumps(result), flush=True)

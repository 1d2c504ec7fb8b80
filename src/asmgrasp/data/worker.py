"""One unit of a collection: its part's trials run and written into the unit's own chunks.

:func:`run_unit` is what every backend runs (one process, a pool's workers, Ray tasks), by
function reference: a unit reads everything it needs from the dataset at its path (the spec, its
entry of the unit table), so the records are the same whatever runs it. Seeds: :mod:`asmgrasp.data.units`.
"""

from __future__ import annotations

import functools
import hashlib
import math
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np

from asmgrasp.cell import cell_from_record
from asmgrasp.data import schema, store
from asmgrasp.data.estimate import EstimateModel, needed_model
from asmgrasp.data.units import trial_seed
from asmgrasp.errors import InputError
from asmgrasp.parts.part import Part
from asmgrasp.parts.registry import get_family

#: Insertion units draw at most this many grasps per record they need (most grasps do not lift).
MAX_DRAWS_PER_RECORD = 12


def _dataset_meta(path: str) -> tuple[dict[str, Any], list[dict[str, Any]], int, int]:
    stat = (Path(path) / "units.json").stat()  # a dataset extended since is read again
    return _dataset_meta_cached(path, stat.st_mtime_ns, stat.st_size)


@lru_cache(maxsize=4)
def _dataset_meta_cached(path: str, mtime: int, size: int) -> tuple[dict[str, Any], list[dict[str, Any]], int, int]:
    ds = store.Dataset(path)
    return ds.spec, ds.unit_table(), ds.per_unit, int(ds.depth.shape[1])


def _load_unit_part(spec: dict[str, Any], entry: dict[str, Any]) -> Part:
    from asmgrasp.parts import FAMILIES, generate_part
    from asmgrasp.parts.files import load_part

    if entry["source"] == "generated":
        return generate_part(FAMILIES[entry["family"]], int(spec["seed"]), int(entry["part_index"]))
    path = Path(entry["source"])
    digest = hashlib.sha256(path.read_bytes()).hexdigest() if path.is_file() else None
    if digest != entry["digest"]:
        raise InputError(f"part file {str(path)!r} changed or vanished since the collection started (digest mismatch)")
    return load_part(path)


def run_unit(path: str, unit: int, model: EstimateModel | None = None) -> tuple[int, int, int]:
    """Run unit ``unit`` of the dataset at ``path`` and write it; returns (unit, records, lifted).
    ``model``: what reads the spec's estimate when it names a model directory."""
    from asmgrasp.sim.noise import NoiseModel

    spec, units, per_unit, pixels = _dataset_meta(path)
    entry = units[unit]
    part = _load_unit_part(spec, entry)
    params: dict[str, Any] = {k: tuple(v) if isinstance(v, list) else v for k, v in spec["noise_model"].items()}
    noise = NoiseModel(**params)
    cols = schema.columns(spec["kind"])
    widths = schema.table_widths(spec["kind"])
    depth = np.zeros((per_unit, pixels, pixels), np.float32)
    real = np.zeros((per_unit, widths["real"]), np.float64)
    ints = np.zeros((per_unit, widths["int"]), np.int64)
    base = {
        "unit": unit,
        "family": get_family(entry["family"]).code,
        "part_index": entry["part_index"],
        "split": entry["split"],
    }
    lifted = 0
    if spec["kind"] == "grasps":
        filled = _grasp_unit(part, spec, unit, per_unit, noise, depth, real, ints, cols, base)
    else:
        filled = _insertion_unit(part, spec, unit, per_unit, noise, depth, real, ints, cols, base, model)
    lifted = int(ints[:filled, cols["lifted"][1]].sum())
    store.write_unit(Path(path), unit, depth, real, ints)
    return unit, filled, lifted


def _put(row_real: np.ndarray, row_int: np.ndarray, cols: dict[str, tuple[str, int, int]], values: dict[str, Any]) -> None:
    for name, value in values.items():
        table, start, width = cols[name]
        target = row_real if table == "real" else row_int
        target[start : start + width] = np.asarray(value, dtype=target.dtype).reshape(width)


def _grasp_values(part: Part, r: Any, grasp: Any, seed: int) -> dict[str, Any]:
    pose = r.part_pose
    centre3 = pose.apply(np.asarray(part.geometric_center))
    centre = centre3[:2]
    frame = pose.apply(np.asarray(part.insertion_frame.position))[:2]
    return {
        "centre": centre3,
        "seed": seed,
        "used": 1,
        "lifted": int(r.lifted),
        "valid": int(r.valid),
        "reason": schema.REASONS.index(r.reason) if r.reason in schema.REASONS else len(schema.REASONS) - 1,
        "steps": r.steps,
        "part_pose": [*pose.position, *pose.quaternion],
        "grasp": grasp.as_array(),
        "grasp_world": list(r.grasp_world),
        "displacement": r.displacement.as_array(),
        "tilt": r.tilt,
        "tilt_roll_pitch": list(r.tilt_roll_pitch),
        "draws": [r.draws[k] for k in schema.DRAWS],
        "frame_xy": frame - centre,
        "max_penetration": r.max_penetration,
    }


def _grasp_unit(part, spec, unit, per_unit, noise, depth, real, ints, cols, base) -> int:  # type: ignore[no-untyped-def]
    from asmgrasp.sim.sampling import sample_grasps
    from asmgrasp.sim.trial import GraspSimulator

    sim = GraspSimulator(part, cell=cell_from_record(spec.get("cell")))
    grasps = sample_grasps(part, per_unit, np.random.default_rng(np.random.SeedSequence([spec["seed"], unit, 1])))
    for k, g in enumerate(grasps):
        seed = trial_seed(spec["seed"], unit, k)
        r = sim.run(g, seed, noise)
        depth[k] = r.depth
        _put(real[k], ints[k], cols, {**base, "trial": k, **_grasp_values(part, r, g, seed)})
    return per_unit


def _insertion_unit(part, spec, unit, per_unit, noise, depth, real, ints, cols, base, model) -> int:  # type: ignore[no-untyped-def]
    from asmgrasp.sim.insert import InsertionSimulator
    from asmgrasp.sim.sampling import sample_grasps

    sim = InsertionSimulator(part, cell=cell_from_record(spec.get("cell")))
    rng = np.random.default_rng(np.random.SeedSequence([spec["seed"], unit, 1]))
    estimator = None
    if spec["estimate"] not in ("zero", "true"):
        model = needed_model(model, spec["estimate"])
        if model.digest(spec["estimate"]) != spec.get("estimate_model_digest"):
            raise InputError(f"the GDN at {spec['estimate']!r} changed since the collection started (digest mismatch)")
        estimator = model.estimator(spec["estimate"])
    filled = 0
    for k in range(per_unit * MAX_DRAWS_PER_RECORD):
        if filled == per_unit:
            break
        g = sample_grasps(part, 1, rng)[0]
        seed = trial_seed(spec["seed"], unit, k)
        if estimator is not None:
            r = sim.insert(g, functools.partial(estimator, part, g), seed, noise)
        else:
            r = sim.insert(g, spec["estimate"], seed, noise)
        if not r.inserted:  # as in the paper, only grasps that lift are used
            continue
        success = np.full(schema.MAX_ATTEMPTS, -1)
        errors = np.full(schema.MAX_ATTEMPTS, np.nan)
        place = np.full((schema.MAX_ATTEMPTS, 4), np.nan)
        for j, a in enumerate(r.attempts[: schema.MAX_ATTEMPTS]):
            success[j], errors[j] = int(a.success), a.error
            place[j] = [a.place["place_dx"], a.place["place_dy"], a.place["place_dz"], a.place["place_dyaw"]]
        values = _grasp_values(part, r.grasp, g, seed)
        values.update(
            {
                "inserted": 1,
                "insert_reason": schema.REASONS.index(r.reason) if r.reason in schema.REASONS else len(schema.REASONS) - 1,
                "best": -1 if r.best is None else r.best,
                "gripper_hit": int(any(a.gripper_hit for a in r.attempts)),
                "attempt_success": success,
                "estimate": r.estimate.as_array(),
                "error": math.nan if r.error is None else r.error,
                "attempt_error": errors,
                "place": place.ravel(),
            }
        )
        depth[filled] = r.grasp.depth
        _put(real[filled], ints[filled], cols, {**base, "trial": filled, **values})
        filled += 1
    for k in range(filled, per_unit):  # slots left empty (too few grasps lifted): marked unused
        _put(real[k], ints[k], cols, {**base, "trial": k, "used": 0, "best": -1, "reason": schema.REASONS.index("not run")})
        errors = np.full(schema.MAX_ATTEMPTS, np.nan)
        _put(
            real[k],
            ints[k],
            cols,
            {"error": math.nan, "attempt_error": errors, "attempt_success": np.full(schema.MAX_ATTEMPTS, -1)},
        )
    return filled


def run_unit_args(args: tuple[str, int, EstimateModel | None]) -> tuple[int, int, int]:
    """:func:`run_unit` of one ``(path, unit, model)`` tuple: what a pool maps and Ray runs (one argument each)."""
    return run_unit(*args)

"""Self-supervised data collection (paper section 3.3): the grasp dataset and the insertion dataset.

Work is split into *units*, one per part: unit ``u`` runs the part's trials and writes them into its
own chunks of the dataset (no locks), then marks itself complete. Everything a unit does follows
from the dataset's spec and ``u`` alone (the part, the grasps, every seed), so the records are the
same whatever runs the units: one process, a pool of processes, or a Ray cluster, in any order. A
collection killed at any moment is resumed by running the same command: complete units are kept,
the others run (again) from the start.

Seeds: the grasps of unit ``u`` come from ``SeedSequence([seed, u, 1])``; trial ``k`` runs with the
seed ``SeedSequence([seed, u, 2, k])`` draws (see :func:`trial_seed`), which the record keeps.
Parts from ``--generate`` are part ``i`` of their family under the dataset's seed; a part's split
(train / val / test) follows from a hash of its identity, so a part is in one split only, in every
dataset made from it.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
import math
import os
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from asmgrasp.cell import cell_from_record
from asmgrasp.data import schema, store
from asmgrasp.data.spec import CollectSpec
from asmgrasp.errors import InputError, SettingError
from asmgrasp.parts.part import Part
from asmgrasp.pool import init_worker, pool_context

#: Insertion units draw at most this many grasps per record they need (most grasps do not lift).
MAX_DRAWS_PER_RECORD = 12


class EstimateModel(Protocol):
    """A trained model whose displacement estimate corrects the insertions, as collection needs it:
    the networks sit above this stage, so the orchestration that collects with one passes it in
    (:class:`asmgrasp.pipeline.estimates.GdnEstimates`). It must pickle (it travels to the workers)."""

    def digest(self, path: str) -> str:
        """The identity of the model at ``path`` (a collection resumes only with the same model)."""
        ...

    def estimator(self, path: str) -> Callable[[Part, Any, Any], Any]:
        """The model at ``path`` (InputError if it is not one) as ``f(part, grasp, grasp_result) -> Displacement``."""
        ...


def trial_seed(seed: int, unit: int, k: int) -> int:
    """The seed of trial ``k`` of unit ``unit`` (63 bits, non-negative)."""
    return int(np.random.SeedSequence([seed, unit, 2, k]).generate_state(1, np.uint64)[0] >> np.uint64(1))


def _split_of(identity: str, fractions: Sequence[float]) -> int:
    u = int.from_bytes(hashlib.sha256(identity.encode()).digest()[:8], "little") / 2.0**64
    return 0 if u < fractions[0] else 1 if u < fractions[0] + fractions[1] else 2


def plan(spec: CollectSpec, warn: Callable[[str], None] = print) -> list[dict[str, Any]]:
    """The units (parts) of ``spec``; corrupt part files are reported through ``warn`` and skipped."""
    from asmgrasp.parts.files import load_part
    from asmgrasp.parts.part import part_name

    units: list[dict[str, Any]] = []
    if spec.generate:
        for family, count in spec.generate:
            for i in range(count):
                name = part_name(family, i)
                units.append({"family": family, "part_index": i, "name": name, "source": "generated", "digest": None})
    else:
        root = Path(spec.parts_dir or "")
        if not root.is_dir():
            raise SettingError("CollectSpec", "parts_dir", f"{str(root)!r} is not a directory")
        files = sorted(root.glob("*.json"))
        if not files:
            raise SettingError("CollectSpec", "parts_dir", f"{str(root)!r} holds no part files (*.json)")
        skipped: list[str] = []
        for i, f in enumerate(files):
            try:
                part = load_part(f)
            except Exception as exc:  # InputError, GeometryError, ...: report and skip
                skipped.append(f"skipping {f.name}: {exc}")
                continue
            data = f.read_bytes()
            units.append(
                {
                    "family": part.family,
                    "part_index": i,
                    "name": part.name,
                    "source": str(f.resolve()),
                    "digest": hashlib.sha256(data).hexdigest(),
                }
            )
        if not units:  # one line: what the first file was
            first = f" ({skipped[0].removeprefix('skipping ')})" if skipped else ""
            raise SettingError("CollectSpec", "parts_dir", f"{str(root)!r}: no readable part files{first}")
        for line in skipped:  # warned only when something is collected
            warn(line)
    for u, entry in enumerate(units):
        identity = f"{entry['family']}/{entry['name']}/{entry['digest'] or spec.seed}"
        entry["unit"] = u
        entry["split"] = _split_of(identity, spec.split)
    return units


def spec_dict(spec: CollectSpec, model: EstimateModel | None = None) -> dict[str, Any]:
    """The spec as stored: everything the records depend on, versions included. ``model``: what
    reads ``spec.estimate`` when it names a model directory."""
    import mujoco

    from asmgrasp import __version__
    from asmgrasp.sim.insert import InsertConfig
    from asmgrasp.sim.noise import get_noise_model
    from asmgrasp.sim.trial import SimConfig

    out = dataclasses.asdict(spec)
    out["generate"] = [list(g) for g in spec.generate]
    out["split"] = list(spec.split)
    out["cell"] = spec.cell.record()
    out["noise_model"] = get_noise_model(spec.noise, spec.cell).to_json()
    out["sim"] = _jsonable(dataclasses.asdict(SimConfig()))
    if spec.kind == "insertions":
        out["insert"] = _jsonable(dataclasses.asdict(InsertConfig()))
        if spec.estimate not in ("zero", "true"):
            model = _needed(model, spec.estimate)
            model.estimator(spec.estimate)  # a clear error for a model that is not a GDN
            out["estimate"] = str(Path(spec.estimate).resolve())
            out["estimate_model_digest"] = model.digest(spec.estimate)
    out["versions"] = {
        "asmgrasp": __version__,
        "mujoco": mujoco.__version__,
        "numpy": np.__version__,
        "schema": schema.SCHEMA_VERSION,
    }
    return dict(_jsonable(out))


def _needed(model: EstimateModel | None, estimate: str) -> EstimateModel:
    if model is None:
        raise InputError(
            f"estimate {estimate!r} names a model: collecting with a model's estimate runs through "
            "asmgrasp.pipeline.estimates (as `asmgrasp collect insertions --estimate MODEL_DIR` does)"
        )
    return model


def _jsonable(value: Any) -> Any:
    return json.loads(json.dumps(value, default=str))


# --- one unit ---------------------------------------------------------------------------------------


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
        "family": schema.FAMILY_CODES[entry["family"]],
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
        model = _needed(model, spec["estimate"])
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


# --- the collection -----------------------------------------------------------------------------------


@dataclass
class Summary:
    path: Path
    units: int
    ran: int
    records: int
    lifted: int
    seconds: float

    def line(self) -> str:
        rate = self.records / self.seconds if self.seconds > 0 and self.ran else 0.0
        if not self.ran:
            return f"{self.path}: complete, {self.units} units; nothing to do"
        return (
            f"{self.path}: {self.ran} units run ({self.units} in all), {self.records} records "
            f"({self.lifted} lifted) in {self.seconds:.1f} s, {rate:.1f} records/s"
        )


def prepare(
    spec: CollectSpec,
    out: Path,
    warn: Callable[[str], None] = print,
    append: bool = False,
    model: EstimateModel | None = None,
) -> store.Dataset:
    """Create the dataset for ``spec`` at ``out``, or open it to resume (the same spec only), or
    with ``append`` extend it by the parts of ``spec`` it does not hold yet (everything else equal)."""
    from asmgrasp.sim.depth import DepthConfig

    out = Path(out)
    want = spec_dict(spec, model)
    if out.exists():
        if not (out / "zarr.json").is_file():
            raise InputError(f"--out {str(out)!r} exists and is not a dataset; expected a new path or a dataset to resume")
        ds = store.Dataset(out)
        if "cell" not in ds.spec and cell_from_record(None).digest() == spec.cell.digest():
            want = {k: v for k, v in want.items() if k != "cell"}  # from before cells: made in the default cell
        if append and ds.spec != want:
            return _append(ds, spec, want, warn)
        if ds.spec != want:
            diff = sorted(k for k in set(want) | set(ds.spec) if want.get(k) != ds.spec.get(k))
            raise InputError(
                f"--out {str(out)!r} is a dataset made with a different spec or by an incompatible version "
                f"(differs in: {', '.join(diff)}); to resume, run the same command with the same asmgrasp; else use a new --out"
            )
        return ds
    units = plan(spec, warn)
    per_unit = spec.trials_per_part
    store.create(out, want, units, per_unit, DepthConfig().pixels)
    return store.Dataset(out)


def _append(ds: store.Dataset, spec: CollectSpec, want: dict[str, Any], warn: Callable[[str], None]) -> store.Dataset:
    """Extend ``ds`` by the units of ``spec`` it lacks: new unit numbers after the old ones (their
    records, seeds included, are those of that number), the spec replaced by the wider one."""
    same = {k: v for k, v in want.items() if k not in ("generate", "parts_dir")}
    old = {k: v for k, v in ds.spec.items() if k not in ("generate", "parts_dir")}
    if same != old:
        diff = sorted(k for k in set(same) | set(old) if same.get(k) != old.get(k))
        raise InputError(f"--append: the dataset differs in more than its parts ({', '.join(diff)}); use a new --out")
    have = {(u["family"], u["name"], u["digest"]) for u in ds.unit_table()}
    units = ds.unit_table()
    for entry in plan(spec, warn):
        if (entry["family"], entry["name"], entry["digest"]) not in have:
            entry["unit"] = len(units)
            units.append(entry)
    if len(units) == ds.units:
        raise InputError("--append: the dataset already holds every part of this command")
    store.extend(ds.path, want, units)
    return store.Dataset(ds.path)


def collect(
    spec: CollectSpec,
    out: Path,
    workers: int = 0,
    backend: str = "local",
    address: str | None = None,
    progress: bool = True,
    warn: Callable[[str], None] = print,
    append: bool = False,
    model: EstimateModel | None = None,
) -> Summary:
    """Collect (or resume) the dataset of ``spec`` at ``out`` with ``workers`` processes (0: all
    cores); with ``append``, extend an existing dataset by the parts of ``spec`` it lacks;
    ``model``: what reads ``spec.estimate`` when it names a model directory (see :class:`EstimateModel`)."""
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 0:
        raise InputError(f"--workers must be a positive integer, got {workers!r}")
    workers = workers or os.cpu_count() or 1
    if backend not in ("local", "ray"):
        raise InputError(f"--backend must be local or ray, got {backend!r}")
    ds = prepare(spec, out, warn, append, model)
    damaged = store.damaged_units(ds.path)
    if damaged:  # a chunk file lost or cut short since: that unit is collected again
        table = ds.unit_table()
        names = ", ".join(f"{u} ({table[u]['name']}: {why})" for u, why in sorted(damaged.items())[:3])
        warn(f"redoing {len(damaged)} damaged unit(s): {names}{' ...' if len(damaged) > 3 else ''}")
        store.forget_units(ds.path, damaged)
    todo = sorted(set(range(ds.units)) - store.done_units(ds.path))
    t0 = time.perf_counter()
    records = lifted = 0
    bar = _bar(len(todo), ds.units - len(todo), progress)
    runner = _run_ray if backend == "ray" else _run_local
    try:
        for _, n, nl in runner(str(ds.path), todo, workers, address, model):
            records += n
            lifted += nl
            bar.update(1)
            bar.set_postfix(records=records, refresh=False)
    finally:
        bar.close()
    return Summary(ds.path, ds.units, len(todo), records, lifted, time.perf_counter() - t0)


def _bar(total: int, initial: int, enabled: bool) -> Any:
    from tqdm import tqdm

    return tqdm(
        total=total + initial, initial=initial, unit="part", disable=not enabled or total == 0, file=sys.stderr, smoothing=0.1
    )


def _run_local(path: str, todo: list[int], workers: int, address: str | None, model: EstimateModel | None) -> Any:
    if workers == 1 or len(todo) <= 1:
        for u in todo:
            yield run_unit(path, u, model)
        return
    with pool_context().Pool(min(workers, len(todo)), initializer=init_worker) as pool:
        yield from pool.imap_unordered(_run_unit_args, [(path, u, model) for u in todo], chunksize=1)


def _run_unit_args(args: tuple[str, int, EstimateModel | None]) -> tuple[int, int, int]:
    return run_unit(*args)


def _check_reachable(address: str) -> None:
    """Refuse a Ray cluster address that does not answer within 5 s (``ray.init`` would retry forever)."""
    import socket

    if address == "auto":
        return
    host, sep, port = address.removeprefix("ray://").rpartition(":")
    if not sep or not port.isdigit() or not host:
        raise InputError(f"--address must be HOST:PORT (a Ray cluster's), or auto; got {address!r}")
    try:
        socket.create_connection((host, int(port)), timeout=5).close()
    except (OSError, ValueError, OverflowError) as exc:
        raise InputError(f"--address {address!r}: no Ray cluster answers there ({exc})") from None


def _run_ray(path: str, todo: list[int], workers: int, address: str | None, model: EstimateModel | None) -> Any:
    try:
        import ray
    except ImportError:
        raise InputError("--backend ray needs Ray: pip install 'asmgrasp[ray]'") from None
    started = False
    if not ray.is_initialized():
        if address:
            _check_reachable(address)
            ray.init(address=address, log_to_driver=False)
        else:
            ray.init(num_cpus=workers, include_dashboard=False, log_to_driver=False)
        started = True
    try:
        remote = ray.remote(num_cpus=1, max_retries=2)(_run_unit_args)
        pending = [remote.remote((path, u, model)) for u in todo]
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            for ref in done:
                yield ray.get(ref)
    finally:
        if started:
            ray.shutdown()

"""Self-supervised data collection (paper section 3.3): the grasp dataset and the insertion dataset.

Work is split into *units*, one per part: unit ``u`` runs the part's trials and writes them into its
own chunks of the dataset (no locks), then marks itself complete. Everything a unit does follows
from the dataset's spec and ``u`` alone (the part, the grasps, every seed), so the records are the
same whatever runs the units: one process, a pool of processes, or a Ray cluster, in any order. A
collection killed at any moment is resumed by running the same command: complete units are kept,
the others run (again) from the start.

The units and their seeds: :mod:`asmgrasp.data.units`; one unit's run: :mod:`asmgrasp.data.worker`.
"""

from __future__ import annotations

import dataclasses
import json
import os
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from asmgrasp.cell import cell_from_record
from asmgrasp.config import is_integer_in
from asmgrasp.data import schema, store
from asmgrasp.data.estimate import EstimateModel, needed_model
from asmgrasp.data.spec import CollectSpec
from asmgrasp.data.units import plan
from asmgrasp.data.worker import run_unit, run_unit_args
from asmgrasp.errors import InputError
from asmgrasp.pool import init_worker, pool_context


def spec_dict(spec: CollectSpec, model: EstimateModel | None = None) -> dict[str, Any]:
    """The spec as stored: everything the records depend on, versions included. ``model``: what
    reads ``spec.estimate`` when it names a model directory."""
    import mujoco

    from asmgrasp import __version__
    from asmgrasp.sim.config import SimConfig
    from asmgrasp.sim.insert_config import InsertConfig
    from asmgrasp.sim.noise import get_noise_model

    out = dataclasses.asdict(spec)
    out["generate"] = [list(g) for g in spec.generate]
    out["split"] = list(spec.split)
    out["cell"] = spec.cell.record()
    out["noise_model"] = get_noise_model(spec.noise, spec.cell).to_json()
    out["sim"] = _jsonable(dataclasses.asdict(SimConfig()))
    if spec.kind == "insertions":
        out["insert"] = _jsonable(dataclasses.asdict(InsertConfig()))
        if spec.estimate not in ("zero", "true"):
            model = needed_model(model, spec.estimate)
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


def _jsonable(value: Any) -> Any:
    return json.loads(json.dumps(value, default=str))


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
    if not is_integer_in(workers, 0):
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
        yield from pool.imap_unordered(run_unit_args, [(path, u, model) for u in todo], chunksize=1)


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
        remote = ray.remote(num_cpus=1, max_retries=2)(run_unit_args)
        pending = [remote.remote((path, u, model)) for u in todo]
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            for ref in done:
                yield ray.get(ref)
    finally:
        if started:
            ray.shutdown()

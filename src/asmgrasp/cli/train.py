"""``asmgrasp train gqn|gdn|iqn``: the networks."""

from __future__ import annotations

import argparse
import functools
from pathlib import Path

from asmgrasp.cli.base import command, setting_arguments, settings_from, stage
from asmgrasp.models.config import TrainConfig
from asmgrasp.parts.registry import family_names_text


def _train_arguments(p: argparse.ArgumentParser, name: str) -> None:
    p.add_argument("--data", required=True, help="a dataset (grasps for GQN and GDN, insertions for IQN)")
    p.add_argument("--out", required=True, help="the model directory (run the same command again to resume)")
    p.add_argument("--family", help=f"{family_names_text()} (IQN: required; GQN/GDN: only that family)")
    p.add_argument("--init", help="a trained GQN's directory to initialise the convolution filters from")
    setting_arguments(p, TrainConfig, _settings(name))
    p.add_argument("--device", default="cpu", help="cpu, cuda or auto")
    from asmgrasp.cli.inputs import cell_arguments

    cell_arguments(p, "the cell the dataset must have been collected in (checked; the networks are for the dataset's cell)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def _settings(name: str) -> tuple[str, ...]:
    """The settings of :class:`TrainConfig` that ``asmgrasp train NAME`` takes as options."""
    own = {"iqn": ("mode",), "gdn": ("uncertainty",)}.get(name, ())
    return ("epochs", "batch", "lr", "patience", "seed", *own)


stage("train", "train GQN, GDN or IQN on a dataset")


@command("train", "iqn", "insertion quality (one per family)", functools.partial(_train_arguments, name="iqn"))
@command("train", "gdn", "post-grasp displacement", functools.partial(_train_arguments, name="gdn"))
@command("train", "gqn", "lift quality", functools.partial(_train_arguments, name="gqn"))
def train_network(args: argparse.Namespace) -> None:
    import json

    from asmgrasp.models.train import train

    cfg = TrainConfig(**settings_from(args, TrainConfig, _settings(args.cmd)))
    from asmgrasp.io import claim_output_dir, mark_output_dir

    claim_output_dir(args.out, "models")
    from asmgrasp.data.store import Dataset
    from asmgrasp.errors import InputError

    if args.cmd == "iqn" and not args.family:
        raise InputError(f"train iqn needs --family ({family_names_text()}): one IQN per family")
    if args.init:
        from asmgrasp.models.io import load_model

        init = load_model(args.init)  # a damaged --init is named before the dataset is read
        if init.config.kind != "gqn":
            raise InputError(f"--init {str(args.init)!r} is a {init.config.kind.upper()}; expected a trained GQN's directory")
    data = Dataset(args.data)
    want_kind = "insertions" if args.cmd == "iqn" else "grasps"
    if data.kind != want_kind:
        raise InputError(f"--data {str(args.data)!r} is a dataset of {data.kind}; {args.cmd.upper()} trains on {want_kind}")
    damage = data.damaged()
    if damage:
        raise InputError(data.describe_damage(damage))
    if args.cell is not None:
        from asmgrasp.cli.inputs import cell_of
        from asmgrasp.models.examples import dataset_cell

        want, have = cell_of(args.cell), dataset_cell(data)
        if want.digest() != have.digest():
            raise InputError(
                f"--cell {args.cell!r} (digest {want.digest()}) is not the cell {str(data.path)!r} was collected in: "
                f"{have.name!r} (digest {have.digest()})"
            )
    metrics = train(args.cmd, args.data, args.out, args.family, args.init, cfg, args.device, not args.no_progress)
    if not metrics:  # a DDP process other than rank 0
        return
    mark_output_dir(Path(args.out), "models")
    keep = {k: v for k, v in metrics.items() if k not in ("history", "calibration", "curve", "per_family", "stages")}
    print(f"{args.cmd} -> {args.out}: {json.dumps(keep)}")

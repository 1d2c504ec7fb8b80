"""``asmgrasp collect ...`` and ``asmgrasp data stats``: the datasets."""

from __future__ import annotations

import argparse
import functools
import sys
from pathlib import Path

from asmgrasp.cli.base import FLAGS, command, integer, setting_arguments, stage
from asmgrasp.data.spec import CollectSpec


def _collect_arguments(p: argparse.ArgumentParser, name: str) -> None:
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--parts", help="a directory of part files")
    src.add_argument("--generate", help="FAMILY:N,...: generate the first N parts of each family under --seed")
    setting_arguments(p, CollectSpec, ("trials_per_part", "seed"), required=("trials_per_part", "seed"))
    p.add_argument("--out", required=True, help="the dataset directory (run the same command again to resume)")
    p.add_argument("--workers", type=integer, default=None, help="processes (default: all cores)")
    p.add_argument("--backend", default="local", help="local (processes, default) or ray")
    p.add_argument("--address", help="a Ray cluster's address (default: start a local one)")
    setting_arguments(p, CollectSpec, ("noise",))
    from asmgrasp.cli.inputs import cell_arguments

    cell_arguments(p)
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--append", action="store_true", help="extend an existing dataset by the parts it lacks")
    if name == "insertions":
        setting_arguments(p, CollectSpec, ("estimate",))


def _stats_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("dataset", help="the dataset directory")
    p.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    p.add_argument("--out", help="directory for the plots (default: DATASET.stats beside it)")
    p.add_argument(
        "--verify", action="store_true", help="check every chunk's bytes against its unit's checksum (reads the dataset)"
    )


stage("collect", "collect the grasp or the insertion dataset")
FLAGS[("CollectSpec", "parts_dir")] = "--parts"  # the settings behind the two ways to name the parts
FLAGS[("CollectSpec", "generate")] = "--generate"
stage("data", "inspect datasets")


@command(
    "collect",
    "insertions",
    "insertion trials of grasps that lift (for IQN)",
    functools.partial(_collect_arguments, name="insertions"),
)
@command("collect", "grasps", "grasp trials (for GQN and GDN)", functools.partial(_collect_arguments, name="grasps"))
def collect_dataset(args: argparse.Namespace) -> None:
    from asmgrasp.cli.inputs import cell_of
    from asmgrasp.data.collect import collect
    from asmgrasp.data.spec import parse_generate
    from asmgrasp.io import check_output_dir

    check_output_dir(args.out)  # collect refuses a directory that is not a dataset of its own

    spec = CollectSpec(
        kind=args.cmd,
        seed=args.seed,
        trials_per_part=args.trials_per_part,
        generate=parse_generate(args.generate) if args.generate else (),
        parts_dir=args.parts,
        noise=args.noise,
        estimate=getattr(args, "estimate", "true"),
        cell=cell_of(args.cell),
    )
    from asmgrasp.errors import InputError

    if args.workers is not None and args.workers < 1:
        raise InputError(f"--workers must be at least 1, got {args.workers}")
    if args.address is not None and args.backend != "ray":
        raise InputError(f"--address {args.address!r} is a Ray cluster's; it needs --backend ray (got --backend {args.backend})")

    def warn(message: str) -> None:
        print(f"warning: {message}", file=sys.stderr)

    from asmgrasp.pipeline.estimates import estimate_model

    summary = collect(
        spec,
        Path(args.out),
        args.workers or 0,
        args.backend,
        args.address,
        not args.no_progress,
        warn,
        args.append,
        estimate_model(spec.estimate),
    )
    print(summary.line())


@command("data", "stats", "summary and plots of a dataset", _stats_arguments)
def data_stats(args: argparse.Namespace) -> None:
    import json

    from asmgrasp.data.stats import plots, summary, text
    from asmgrasp.data.store import Dataset, done_units
    from asmgrasp.io import check_output_dir, claim_output_dir, mark_output_dir

    ds = Dataset(args.dataset)
    damage = ds.damaged(deep=args.verify)
    if damage:
        from asmgrasp.errors import InputError

        raise InputError(ds.describe_damage(damage))
    out = check_output_dir(args.out) if args.out is not None else ds.path.with_name(ds.path.name + ".stats")
    if not args.json:
        claim_output_dir(out, "stats")
    try:
        s = summary(ds)
    except (IndexError, ValueError, KeyError, TypeError) as exc:  # values no collection writes (bytes changed in place)
        from asmgrasp.errors import InputError

        raise InputError(
            f"dataset {str(ds.path)!r} holds values no collection writes ({type(exc).__name__}: {str(exc)[:120]}); "
            "check it with data stats --verify, or collect it again"
        ) from None
    if args.verify:
        print(f"verified: every chunk of the {len(done_units(ds.path))} complete unit(s) matches its checksum", file=sys.stderr)
    if args.json:
        print(json.dumps(s))
        return
    print(text(s))
    for p in plots(ds, s, out):
        print(f"  picture: {p}")
    mark_output_dir(out, "stats")

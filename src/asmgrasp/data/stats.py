"""A dataset's summary (counts, lift rates, validity, displacement and error statistics) and plots."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from asmgrasp.data import schema
from asmgrasp.data.store import Dataset, done_units
from asmgrasp.parts.registry import FAMILIES, get_family
from asmgrasp.tasks import families, task_for

SPLITS = {v: k for k, v in schema.SPLIT_CODES.items()}


def _pct(values: np.ndarray, scale: float) -> dict[str, float]:
    if not len(values):
        return {}
    v = values * scale
    return {
        "mean": round(float(v.mean()), 4),
        "std": round(float(v.std()), 4),
        "p5": round(float(np.percentile(v, 5)), 4),
        "p50": round(float(np.percentile(v, 50)), 4),
        "p95": round(float(np.percentile(v, 95)), 4),
    }


def summary(ds: Dataset) -> dict[str, Any]:
    """The summary as a JSON-able dict (``records``: used records; ``digest``: see Dataset.digest)."""
    fields = ["family", "split", "used", "lifted", "valid", "reason", "displacement", "tilt", "part_index"]
    if ds.kind == "insertions":
        fields += ["best", "error", "gripper_hit"]
    data = {f: ds.field(f) for f in fields}
    used = data["used"].astype(bool)
    out: dict[str, Any] = {
        "path": str(ds.path),
        "kind": ds.kind,
        "schema_version": schema.SCHEMA_VERSION,
        "records": int(used.sum()),
        "slots": len(ds),
        "units": ds.units,
        "units_done": len(done_units(ds.path)),
        "complete": ds.complete,
        "trials_per_part": ds.per_unit,
        "seed": ds.spec["seed"],
        "noise_model": ds.spec["noise_model"]["name"],
    }
    if ds.kind == "insertions":
        out["estimate"] = ds.spec["estimate"]
    families: dict[str, Any] = {}
    for code, name in ((f.code, f.name) for f in FAMILIES.values()):
        sel = used & (data["family"] == code)
        if not sel.any():
            continue
        lifted = data["lifted"][sel].astype(bool)
        valid = data["valid"][sel].astype(bool)
        reasons = {schema.REASONS[r]: int(np.sum(data["reason"][sel] == r)) for r in np.unique(data["reason"][sel])}
        disp = data["displacement"][sel][lifted]
        fam: dict[str, Any] = {
            "records": int(sel.sum()),
            "parts": len(np.unique(data["part_index"][sel])),
            "lift_rate": round(float(lifted.mean()), 4),
            "valid_rate": round(float(valid.mean()), 4),
            "reasons": reasons,
            "displacement_mm_deg": {
                "dx": _pct(disp[:, 0], 1e3),
                "dy": _pct(disp[:, 1], 1e3),
                "dz": _pct(disp[:, 2], 1e3),
                "dtheta": _pct(disp[:, 3], 180 / math.pi),
            },
            "tilt_deg": _pct(data["tilt"][sel][lifted], 180 / math.pi),
        }
        if ds.kind == "insertions":
            top = task_for(name).metric.top
            if not top:  # a continuous result: the error
                fam["error_mm"] = _pct(data["error"][sel], 1e3)
            else:
                best = data["best"][sel]
                fam["best"] = {
                    "mean": round(float(best.mean()), 4),
                    "histogram": [int(np.sum(best == k)) for k in range(top + 1)],
                }
            fam["gripper_hit_rate"] = round(float(data["gripper_hit"][sel].mean()), 4)
        families[name] = fam
    out["families"] = families
    splits = {}
    for code, name in SPLITS.items():
        sel = used & (data["split"] == code)
        splits[name] = {"records": int(sel.sum()), "units": len(np.unique(ds.field("unit")[sel]))}
    out["splits"] = splits
    out["bytes_on_disk"] = ds.disk_bytes()
    out["bytes_per_record"] = round(out["bytes_on_disk"] / max(1, out["records"]), 1)
    out["digest"] = ds.digest()
    return out


def text(s: dict[str, Any]) -> str:
    lines = [
        f"{s['path']}: {s['kind']} dataset, schema v{s['schema_version']}, {s['records']} records "
        f"({s['units_done']}/{s['units']} parts done{'' if s['complete'] else ', INCOMPLETE'}), seed {s['seed']}, "
        f"noise {s['noise_model']!r}" + (f", estimate {s['estimate']!r}" if "estimate" in s else ""),
        "  splits: " + ", ".join(f"{k} {v['units']} parts / {v['records']} records" for k, v in s["splits"].items()),
    ]
    for name, f in s["families"].items():
        d = f["displacement_mm_deg"]
        disp = ", ".join(f"{k} {v.get('mean', float('nan')):+.2f}+-{v.get('std', float('nan')):.2f}" for k, v in d.items())
        lines.append(
            f"  {name:8s} {f['records']:7d} records, {f['parts']} parts, lift {f['lift_rate']:.1%}, valid {f['valid_rate']:.1%}; "
            f"displacement (mm, deg) {disp}"
        )
        if "best" in f:
            lines.append(
                f"           {task_for(name).metric.label}: mean {f['best']['mean']:.2f}, histogram {f['best']['histogram']}"
            )
        if f.get("error_mm"):
            e = f["error_mm"]
            lines.append(f"           error (mm): median {e['p50']:.2f}, mean {e['mean']:.2f}, p95 {e['p95']:.2f}")
    lines.append(
        f"  {s['bytes_on_disk'] / 1e6:.1f} MB on disk, {s['bytes_per_record']:.0f} bytes per record; digest {s['digest']}"
    )
    return "\n".join(lines)


def plots(ds: Dataset, s: dict[str, Any], out: Path) -> list[Path]:
    """Lift rate per family, displacement histograms, and (insertions) error histograms."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from asmgrasp.io import save_figure

    out.mkdir(parents=True, exist_ok=True)
    written = []
    names = list(s["families"])
    fig, ax = plt.subplots(figsize=(4.5, 3.2), dpi=110)
    ax.bar(names, [s["families"][n]["lift_rate"] for n in names], color="#3182bd")
    ax.set_ylim(0, 1)
    ax.set_ylabel("lift rate")
    ax.set_title(f"{ds.path.name}: lift rate per family", fontsize=9)
    written.append(save_figure(fig, out / "lift_rate.png"))

    family = ds.field("family")
    used = ds.field("used").astype(bool)
    lifted = ds.field("lifted").astype(bool) & used
    disp = ds.field("displacement")
    fig, axes = plt.subplots(1, 4, figsize=(13, 3.0), dpi=110)
    labels = ("dx (mm)", "dy (mm)", "dz (mm)", "dtheta (deg)")
    scale = (1e3, 1e3, 1e3, 180 / math.pi)
    for j, ax in enumerate(axes):
        for n in names:
            sel = lifted & (family == get_family(n).code)
            ax.hist(disp[sel, j] * scale[j], bins=40, alpha=0.5, label=n)
        ax.set_xlabel(labels[j], fontsize=8)
    axes[0].legend(fontsize=7)
    fig.suptitle("displacement of lifted grasps", fontsize=9)
    fig.tight_layout()
    written.append(save_figure(fig, out / "displacement.png"))

    if ds.kind == "insertions":
        best, error = ds.field("best"), ds.field("error")
        shown = families()  # the panels' order: the registry's
        fig, axes = plt.subplots(1, len(shown), figsize=(4 * len(shown), 3.0), dpi=110)
        for ax, n in zip(axes, shown, strict=True):
            sel = used & (family == get_family(n).code)
            metric = task_for(n).metric
            if not metric.top:
                ax.hist(np.clip(error[sel] * 1e3, 0, 60), bins=30, color="#e6550d")
                ax.set_xlabel(f"{metric.label.replace(' (mm)', '')} (mm, 60 = 60 or more)", fontsize=8)
            else:
                top = metric.top
                ax.bar(range(top + 1), [int(np.sum(best[sel] == k)) for k in range(top + 1)], color="#31a354")
                ax.set_xlabel(metric.label, fontsize=8)
            ax.set_title(f"{n}: {int(sel.sum())} records", fontsize=9)
        fig.tight_layout()
        written.append(save_figure(fig, out / "errors.png"))
    return written

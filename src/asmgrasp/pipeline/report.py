"""The evaluation report: report.md, figures in the style of the paper's Figs. 6-7, and a gallery
of example trials in the style of its Fig. 8."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from asmgrasp.planner.spec import SPECS
from asmgrasp.tasks import task_for


def _bars(ax: Any, metrics: dict[str, Any], key: str, label: str) -> None:
    names = [v for v in SPECS if v in metrics["variants"]]
    vals = [metrics["variants"][v].get(key, math.nan) for v in names]
    cis = [metrics["variants"][v].get(f"{key}_ci", [math.nan, math.nan]) for v in names]
    err = np.array(
        [[max(0.0, v - c[0]), max(0.0, c[1] - v)] if not math.isnan(v) else [0, 0] for v, c in zip(vals, cis, strict=True)]
    ).T
    ax.bar(
        range(len(names)),
        [0 if math.isnan(v) else v for v in vals],
        yerr=np.nan_to_num(err),
        color=[SPECS[v].colour for v in names],
        capsize=3,
    )
    ax.set_xticks(range(len(names)), names, rotation=30, fontsize=7)
    ax.set_ylabel(label, fontsize=8)


def figures(out: Path, metrics: dict[str, Any], models_dir: str | None) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from asmgrasp.io import save_figure

    family = metrics["family"]
    metric = task_for(family).metric
    task = (metric.key, metric.label)
    fig, axes = plt.subplots(1, 4, figsize=(14, 3.3), dpi=110)
    _bars(axes[0], metrics, "lift_rate", "lift success rate")
    _bars(axes[1], metrics, "rmse_mm", "displacement RMSE (mm)")
    _bars(axes[2], metrics, "rmse_deg", "displacement RMSE (deg)")
    _bars(axes[3], metrics, task[0], task[1])
    fig.suptitle(f"{family}s: {metrics['variants']['full']['n']} paired trials per variant (95% bootstrap intervals)", fontsize=9)
    fig.tight_layout()
    paths = [save_figure(fig, out / "variants.png")]
    if models_dir is not None:
        curves = {}
        for mode, name in (
            ("ordinal (the planner's)", f"iqn_{family}"),
            ("curriculum", f"iqn_{family}_curriculum"),
            ("direct", f"iqn_{family}_direct"),
        ):
            f = Path(models_dir) / name / "metrics.json"
            if f.is_file():
                curves[mode] = json.loads(f.read_text()).get("curve", [])
        if curves:
            fig, ax = plt.subplots(figsize=(4.8, 3.2), dpi=110)
            for mode, c in curves.items():
                ax.plot(range(1, len(c) + 1), c, marker="o", markersize=3, label=mode)
            ax.set_xlabel("epoch")
            ax.set_ylabel("validation accuracy, final threshold")
            ax.set_title(f"IQN ({family}): ordinal, curriculum and direct", fontsize=9)
            ax.legend(fontsize=7)
            paths.append(save_figure(fig, out / "iqn_curves.png"))
    return paths


def gallery(
    out: Path, metrics: dict[str, Any], rows: list[dict[str, Any]], sources: list[str] | None = None
) -> tuple[list[tuple[str, Path]], list[str]]:
    """Fig. 8's kinds of example: a good grasp, a displacement misprediction, a grasp too close to
    the insertion frame; each re-simulated from its row for the pictures, on the part the row was
    evaluated on (``sources[i]``: part ``i``'s file, ``evaluate --parts-dir``; else generated) in
    the cell its trials ran in. An example whose re-simulation is refused (its grasp is the
    planner's own, never a user's: the run stands) is left out and said why; returns the pictures
    and those reasons."""
    from asmgrasp.errors import AsmgraspError

    full = [r for r in rows if r["variant"] == "full" and r["inserted"]]
    lifted = [r for r in rows if r["variant"] == "full" and r["lifted"] and r["err_mm"] is not None]
    near = [r for r in rows if r["near_frame"] and r["inserted"] and r["variant"] in ("gqn_only", "gqn_gdn", "random")]
    picks = []
    if full:
        picks.append(("a good grasp (full cascade)", min(full, key=lambda r: r["measure"])))
    if lifted:
        picks.append(("a displacement misprediction (full cascade)", max(lifted, key=lambda r: r["err_mm"])))
    if near:
        picks.append(("a grasp within 2 cm of the insertion frame", max(near, key=lambda r: r["measure"])))
    out_paths, left_out = [], []
    for k, (title, r) in enumerate(picks):
        named = f"{title}: {r['variant']}, part {r['part']}, trial {r['trial']}"
        try:
            out_paths.append((named, _example(out / f"example_{k}.png", metrics["config"], r, sources)))
        except AsmgraspError as exc:
            left_out.append(f"{named}: not drawn ({exc})")
    return out_paths, left_out


def _example(path: Path, cfg: dict[str, Any], r: dict[str, Any], sources: list[str] | None) -> Path:
    """Row ``r``'s trial simulated again and drawn to ``path``: its part, cell, search and draws."""
    from asmgrasp.cell import get_cell
    from asmgrasp.parts import FAMILIES, generate_part
    from asmgrasp.parts.files import load_part
    from asmgrasp.parts.registry import EVAL_SEED_BASE
    from asmgrasp.sim.insert import InsertionSimulator
    from asmgrasp.sim.render import insertion_picture
    from asmgrasp.tasks import task_of, with_search
    from asmgrasp.types import Displacement, Grasp, wrap_angle

    source = sources[r["part"]] if sources else None
    part = load_part(source) if source else generate_part(FAMILIES[cfg["family"]], EVAL_SEED_BASE + cfg["seed"], r["part"])
    world = get_cell(cfg.get("world") or cfg.get("cell"))
    sim = InsertionSimulator(part, cell=world, task=with_search(task_of(part), cfg.get("search")))
    e = r["estimate"]
    res = sim.insert(Grasp.wrapped(*r["grasp"]), Displacement(e[0], e[1], e[2], wrap_angle(e[3])), r["seed"], cfg["noise"])
    return insertion_picture(part, res, sim.fixture, path, sim.scene.fixture_origin)


def _fmt(v: Any, ci: Any = None, digits: int = 3) -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "-"
    text = f"{v:.{digits}f}"
    if ci and not any(math.isnan(c) for c in ci):
        text += f" [{ci[0]:.{digits}f}, {ci[1]:.{digits}f}]"
    return text


def _pool_words(c: dict[str, Any]) -> str:
    pool = "GQN survivors" if c.get("oracle_pool") == "survivors" else "candidates"
    draws = int(c.get("oracle_draws", 1))
    return pool + ("" if draws == 1 else f"; oracle_model averages {draws} independent draws")


def write_report(
    out: Path, metrics: dict[str, Any], rows: list[dict[str, Any]], models_dir: str | None, sources: list[str] | None = None
) -> Path:
    """``out/report.md`` with its figures and examples (``sources``: the part files evaluated, by index)."""
    family = metrics["family"]
    task = task_for(family).metric.key
    figs = figures(out, metrics, models_dir)
    examples, left_out = gallery(out, metrics, rows, sources)
    c = metrics["config"]
    parts = f"{len(sources)} part file(s) of `{c['parts_dir']}`" if sources else f"{c['parts']} novel parts"
    lines = [
        f"# Evaluation: {family}s",
        "",
        f"{parts} x {c['trials']} trials, seed {c['seed']}, noise `{c['noise']}`, {c['candidates']} candidates "
        + (f"(oracles: the first {c['oracle_candidates']} {_pool_words(c)})" if c.get("oracles", True) else "(no oracles)")
        + (
            f"; verified: the cascade's best {c['verify']} checked under {c['verify_draws']} simulated draws each"
            if c.get("verify")
            else ""
        )
        + f", models `{models_dir or 'shipped'}`. "
        "Every variant saw the same parts, "
        "poses, candidates and noise draws. Intervals: 95% bootstrap over trials.",
        "",
        f"| variant | n | lift rate | RMSE (mm) | floor (mm) | RMSE (deg) | {task} | inserted |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for v in (v for v in SPECS if v in metrics["variants"]):
        m = metrics["variants"][v]
        lines.append(
            f"| {v} | {m['n']} | {_fmt(m['lift_rate'], m['lift_rate_ci'])} | {_fmt(m['rmse_mm'], m['rmse_mm_ci'], 1)} | "
            f"{_fmt(m.get('floor_rmse_mm', math.nan), None, 1)} | "
            f"{_fmt(m['rmse_deg'], m['rmse_deg_ci'], 1)} | {_fmt(m[task], m[task + '_ci'], 2)} | {m['n_inserted']} |"
        )
    if any("floor_rmse_mm" in m for m in metrics["variants"].values()):
        lines += [
            "",
            f"floor: the RMS spread of each chosen grasp's displacement over the executed draw and {c['floor_draws']} "
            "independent ones, what no model of that grasp could know; RMSE above it is the model's.",
        ]
    rel = metrics["relative_improvement_full_vs_gqn_only"]
    lines += [
        "",
        f"Measure for the comparison: {metrics['measure']}, lower is better. Full cascade against GQN-only: "
        f"{_fmt(100 * rel, None, 1)}% (the paper: {100 * metrics['paper_relative_improvement']:.1f}%). "
        f"Gap to the oracle: {_fmt(metrics['gap_to_oracle'], None, 2)}; to the honest oracle (`oracle_model`, which "
        f"cannot know the executed draw): {_fmt(metrics.get('gap_to_oracle_model'), None, 2)} "
        f"({_fmt(100 * metrics.get('relative_gap_to_oracle_model', math.nan), None, 1)}%).",
        "",
    ]
    paired = metrics.get("paired_vs_full", {})
    if paired:
        lines += [
            f"Paired differences of the measure against `full` (variant minus full, {metrics['measure']}; trials where both "
            "inserted; 95% bootstrap):",
            "",
            "| variant | pairs | mean difference |",
            "|---|---|---|",
        ]
        lines += [f"| {v} | {d['n']} | {_fmt(d['mean'], d['ci'], 2)} |" for v, d in paired.items()]
        lines.append("")
    lines += [f"![{p.stem}]({p.name})" for p in figs]
    lines += ["", "## Examples (as in the paper's Fig. 8)", ""]
    for title, p in examples:
        lines += [f"{title}", "", f"![{p.stem}]({p.name})", ""]
    lines += [f"{len(left_out)} example(s) left out:", ""] + [f"- {why}" for why in left_out] if left_out else []
    path = out / "report.md"
    path.write_text("\n".join(lines) + "\n")
    return path

"""The numbers of ``benchmarks/plan_from_camera.py`` from its scenes' rows: per family and sensor
the refusals, the located pose's error, the same grasp and the paired outcomes with their 95%
bootstrap intervals (:func:`summarise`), and the result as a markdown table (:func:`markdown`)."""

from __future__ import annotations

import re
from typing import Any

import numpy as np

from benchmarks.common import FAMILIES


def bootstrap(d: list[float], seed: int) -> dict[str, Any]:
    from asmgrasp.pipeline.summary import bootstrap_ci

    x = np.asarray(d, float)
    if not len(x):
        return {"n": 0}
    return {"n": len(x), "mean": round(float(x.mean()), 4), "ci": [round(v, 4) for v in bootstrap_ci(x, np.mean, 2000, seed)]}


def quantiles(values: list[float]) -> dict[str, Any]:
    if not values:
        return {}
    v = np.asarray(values, float)
    return {
        "median": round(float(np.median(v)), 3),
        "p95": round(float(np.quantile(v, 0.95)), 3),
        "max": round(float(v.max()), 3),
    }


def _reason(text: str) -> str:
    return re.sub(r"[-+]?\d+(\.\d+)?", "#", text)


def _executed(seen: dict[str, Any], arm: str) -> dict[str, Any] | None:
    """The located plan's execution a scene has in ``arm`` (modulo_symmetry: the as-is one where
    there is one), None where the scene was refused."""
    return seen.get("as_is") or (seen.get(arm) if arm != "as_is" else None)


def summarise(rows: list[dict[str, Any]], family: str, sensor: str, seed: int) -> dict[str, Any]:
    """One family's and sensor's numbers (see the module docstring)."""
    n = len(rows)
    seen = [r["sensors"][sensor] for r in rows]
    untrusted = [s for s in seen if not s["trusted"]]
    tilted = [s for s in seen if s["trusted"] and "as_is" not in s]
    reasons: dict[str, int] = {}
    for s in untrusted:
        reasons[_reason(s["reason"])] = reasons.get(_reason(s["reason"]), 0) + 1
    out: dict[str, Any] = {
        "scenes": n,
        "trusted": sum(s["trusted"] for s in seen),
        "refused_not_trusted": len(untrusted),
        "refused_not_on_bottom_face": len(tilted),
        "not_trusted_reasons": reasons,
        "not_on_bottom_face": sorted({_reason(s.get("not_upright", "")) for s in tilted}),
        "not_on_bottom_face_equivalent": sorted({_reason(s.get("equivalent", "")) for s in tilted}),
        "camera_frame_error_trusted": {
            "centre_mm": quantiles([s["camera_frame"]["centre_mm"] for s in seen if s["trusted"] and "camera_frame" in s]),
            "rotation_deg": quantiles([s["camera_frame"]["rotation_deg"] for s in seen if s["trusted"] and "camera_frame" in s]),
        },
        "locate_cpu_s": quantiles([s["locate_cpu_s"] for s in seen]),
        "render_s": quantiles([s["render_s"] for s in seen]),
    }
    for arm in ("as_is", "modulo_symmetry"):
        # as_is: the scenes table_pose_of accepts; modulo_symmetry: those and the ones a symmetric equivalent rescues
        executed = [(r["true"], _executed(s, arm)) for r, s in zip(rows, seen, strict=True)]
        pairs: list[tuple[dict[str, Any], dict[str, Any]]] = [(t, a) for t, a in executed if a is not None]
        if arm == "modulo_symmetry" and len(pairs) == len([s for s in seen if "as_is" in s]):
            out[arm] = "the same scenes as as_is (no refused pose had an upright symmetric equivalent)"
            continue
        acc = [a for _, a in pairs]
        res: dict[str, Any] = {
            "accepted": len(acc),
            "accepted_share": round(len(acc) / max(n, 1), 3),
            "table_pose_error": {
                "xy_mm": quantiles([a["xy_mm"] for a in acc]),
                "yaw_deg": quantiles([a["yaw_deg"] for a in acc]),
                "rotation_mod_symmetry_deg": quantiles([a["rotation_mod_symmetry_deg"] for a in acc]),
                "within_5mm_5deg": round(
                    sum(a["xy_mm"] <= 5 and a["rotation_mod_symmetry_deg"] <= 5 for a in acc) / max(len(acc), 1), 3
                ),
                "within_1mm_1deg": round(
                    sum(a["xy_mm"] <= 1 and a["rotation_mod_symmetry_deg"] <= 1 for a in acc) / max(len(acc), 1), 3
                ),
            },
            "same_candidate": round(sum(a["same_candidate"] for a in acc) / max(len(acc), 1), 3),
            "same_grasp_2mm_2deg": round(sum(a["same_grasp"] for a in acc) / max(len(acc), 1), 3),
        }
        arms: dict[str, dict[str, Any]] = {}
        for key, label in (("lifted", "lifted"), ("inserted", "inserted"), ("graded", "graded")):
            t = [float(p[0][key]) for p in pairs]
            a = [float(p[1][key]) for p in pairs]
            arms[label] = {
                "true": round(float(np.mean(t)), 4) if t else None,
                "located": round(float(np.mean(a)), 4) if a else None,
                "located_minus_true": bootstrap([x - y for x, y in zip(a, t, strict=True)], seed),
            }
        both = [(t["value"], a["value"]) for t, a in pairs if t["inserted"] and a["inserted"]]
        arms["value"] = {
            "measure": {"bracket": "error mm (lower is better)", "gear": "best peg 0-6", "shape": "best slot 0-4"}[family],
            "true": round(float(np.mean([b[0] for b in both])), 4) if both else None,
            "located": round(float(np.mean([b[1] for b in both])), 4) if both else None,
            "located_minus_true": bootstrap([b[1] - b[0] for b in both], seed),
        }
        # every scene: a refused one is not executed (graded 0), as a robot that will not act
        refused_zero = [
            (float(r["true"]["graded"]), float((_executed(s, arm) or {"graded": 0.0})["graded"]))
            for r, s in zip(rows, seen, strict=True)
        ]
        arms["graded_all_scenes_refused_as_0"] = {
            "true": round(float(np.mean([t for t, _ in refused_zero])), 4) if refused_zero else None,
            "located": round(float(np.mean([a for _, a in refused_zero])), 4) if refused_zero else None,
            "located_minus_true": bootstrap([a - t for t, a in refused_zero], seed),
        }
        res["outcomes"] = arms
        g = arms["graded"]["located_minus_true"]
        res["graded_difference_interval_holds_0"] = bool(g.get("n") and g["ci"][0] <= 0.0 <= g["ci"][1])
        res["measured"] = _measured(rows, seen, arm, seed)
        out[arm] = res
    return out


def _measured(rows: list[dict[str, Any]], seen: list[dict[str, Any]], arm: str, seed: int) -> dict[str, Any]:
    """The networks on the measured image beside the rendered one, on the scenes ``arm`` executes:
    each outcome's mean on the true pose, rendered and measured, and the paired differences
    measured - rendered and measured - true (95% bootstrap); the same grasp as the rendered image's;
    how far the two images are apart (mm)."""
    trios = []
    for r, s in zip(rows, seen, strict=True):
        rendered = _executed(s, arm)
        if rendered is not None and "measured" in rendered:
            trios.append((r["true"], rendered, rendered["measured"]))
    if not trios:
        return {"n": 0}
    out: dict[str, Any] = {"n": len(trios)}
    for key in ("lifted", "inserted", "graded"):
        t, a, m = ([float(x[i][key]) for x in trios] for i in range(3))
        out[key] = {
            "true": round(float(np.mean(t)), 4),
            "rendered": round(float(np.mean(a)), 4),
            "measured": round(float(np.mean(m)), 4),
            "measured_minus_rendered": bootstrap([y - x for x, y in zip(a, m, strict=True)], seed),
            "measured_minus_true": bootstrap([y - x for x, y in zip(t, m, strict=True)], seed),
        }
    both = [(a["value"], m["value"]) for _, a, m in trios if a["inserted"] and m["inserted"]]
    out["value_measured_minus_rendered"] = bootstrap([m - a for a, m in both], seed)
    out["same_candidate_as_rendered"] = round(float(np.mean([np.allclose(a["grasp"], m["grasp"]) for _, a, m in trios])), 3)
    out["same_grasp_as_true_2mm_2deg"] = round(float(np.mean([m["same_grasp"] for _, _, m in trios])), 3)
    out["image_mm"] = {k: quantiles([m["image_mm"][k] for _, _, m in trios]) for k in ("part_median", "mean", "over_5mm_share")}
    g = out["graded"]["measured_minus_rendered"]
    out["graded_difference_interval_holds_0"] = bool(g.get("n") and g["ci"][0] <= 0.0 <= g["ci"][1])
    return out


def _ci(d: dict[str, Any], digits: int = 2) -> str:
    if not d.get("n"):
        return "-"
    lo, hi = d["ci"]
    return f"{d['mean']:+.{digits}f} [{lo:+.{digits}f}, {hi:+.{digits}f}]"


def markdown(result: dict[str, Any], sensors: tuple[str, ...]) -> str:
    """The result as a markdown table (the ``as_is`` arm: what ``plan --depth`` does today)."""
    head = (
        "| family | sensor | refused: not trusted / not on its face | table pose error, median (p95): mm, deg "
        "| same grasp | graded: true -> located | located - true (paired) | task measure, located - true |"
    )
    lines = [head, "|---|---|---|---|---|---|---|---|"]
    for family in FAMILIES:
        for sensor in sensors:
            m = result.get(family, {}).get(sensor)
            if m is None:
                continue
            a = m["as_is"]
            e, o = a["table_pose_error"], a["outcomes"]
            xy, rot = e["xy_mm"], e["rotation_mod_symmetry_deg"]
            err = f"{xy['median']:.2f} ({xy['p95']:.2f}), {rot['median']:.2f} ({rot['p95']:.2f})" if xy else "-"
            graded = f"{o['graded']['true']:.2f} -> {o['graded']['located']:.2f}" if a["accepted"] else "-"
            lines.append(
                f"| {family} | {sensor} | {m['refused_not_trusted']} / {m['refused_not_on_bottom_face']} of {m['scenes']} "
                f"| {err} | {a['same_grasp_2mm_2deg']:.2f} ({a['accepted']}) | {graded} "
                f"| {_ci(o['graded']['located_minus_true'])} | {_ci(o['value']['located_minus_true'])} |"
            )
    lines += ["", measured_markdown(result, sensors)]
    return "\n".join(lines)


def measured_markdown(result: dict[str, Any], sensors: tuple[str, ...], arm: str = "modulo_symmetry") -> str:
    """The networks on the measured image beside the rendered one (``arm``: the scenes it executes;
    modulo_symmetry, the planner's own, falls back to as_is where they are the same scenes)."""
    head = (
        "| family | sensor | scenes | graded: true / rendered / measured | measured - rendered (paired) "
        "| inserted: measured - rendered | task measure: measured - rendered | image: part's median mm (p95) |"
    )
    lines = [head, "|---|---|---|---|---|---|---|---|"]
    for family in FAMILIES:
        for sensor in sensors:
            m = result.get(family, {}).get(sensor)
            if m is None:
                continue
            a = m[arm] if isinstance(m.get(arm), dict) else m["as_is"]
            x = a.get("measured", {"n": 0})
            if not x["n"]:
                continue
            g, im = x["graded"], x["image_mm"]["part_median"]
            lines.append(
                f"| {family} | {sensor} | {x['n']} | {g['true']:.2f} / {g['rendered']:.2f} / {g['measured']:.2f} "
                f"| {_ci(g['measured_minus_rendered'])} | {_ci(x['inserted']['measured_minus_rendered'])} "
                f"| {_ci(x['value_measured_minus_rendered'])} | {im['median']:.2f} ({im['p95']:.2f}) |"
            )
    return "\n".join(lines)

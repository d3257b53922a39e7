"""A diagnosis result as text: ``diagnose.md`` (tables per keypoint index, the execution's
failures and landings, per episode) and the few lines the script prints."""

from __future__ import annotations

import collections
from typing import Any, Mapping, Sequence

from cliport6d.diagnose.execution import LANDING_RADIUS_M
from cliport6d.diagnose.offline import METRICS
from cliport6d.report import markdown_table

# The per-keypoint counts above the metric rows: (field, row label).
COUNT_ROWS = (("n_labelled", "labelled keypoints"), ("n_predicted", "predicted (of labelled)"),
              ("n_missing", "missing (decode stopped early)"), ("n_extra", "extra (beyond the labels)"))


def _cell(s: dict | None, kind: str, name: str) -> str:
    if s is None:
        return "-"
    if kind == "frac":
        return f"{100 * s['frac']:.0f}%"
    if kind == "rank":
        return f"{s['median']:.0f} / {100 * s['top1']:.0f}%"
    digits = 4 if name.endswith("_m") or "prob" in name or "gripper" in name else 2
    return f"{s['mean']:.{digits}f} / {s['median']:.{digits}f}"


def keypoint_table(agg: Mapping[str, Any]) -> str:
    """Markdown: one column per keypoint index, one row per metric (rows without data left out)."""
    per_k = {int(k): v for k, v in agg["per_keypoint"].items()}
    ks = sorted(per_k)
    rows = [[label, *(per_k[k][key] for k in ks)] for key, label in COUNT_ROWS]
    for name, label, kind in METRICS:
        cells = [per_k[k]["metrics"].get(name) for k in ks]
        if any(c is not None for c in cells):
            rows.append([label, *(_cell(c, kind, name) for c in cells)])
    return "\n".join(markdown_table(["metric", *(f"k={k}" for k in ks)], rows))


def _by_keypoint(title: str, counts: Sequence[Mapping[str, Any]], column: str) -> list[str]:
    """Markdown lines of ``counts`` (rows of ``keypoint``, ``column``, ``count``): a row per keypoint
    index (None last, shown as ``-``), a column per value of ``column``."""
    values = sorted({r[column] for r in counts})
    by_k: dict[int | None, dict] = collections.defaultdict(dict)
    for r in counts:
        by_k[r["keypoint"]][r[column]] = r["count"]
    ks = sorted(by_k, key=lambda k: (k is None, k or 0))
    return markdown_table([title, *values], [["-" if k is None else k, *(by_k[k].get(v, 0) for v in values)] for k in ks])


def _steps_text(steps: Sequence[Mapping[str, Any]]) -> str:
    """One episode's steps in a cell: ``t0: ok; t1: k=1 move:...`` with what the keypoints landed on."""
    return "; ".join(f"t{st['t']}: " + ("ok" if st["reason"] is None else
                                         f"k={'-' if st['failed_keypoint'] is None else st['failed_keypoint']} {st['reason']}")
                     + (f" ({' -> '.join(st['landed'])})" if st.get("landed") and None not in st["landed"] else "")
                     for st in steps) or "(no steps)"


def _execution_lines(ex: Mapping[str, Any]) -> list[str]:
    s = ex["summary"]
    out = [
        "",
        "## Execution in the simulator (the demos' seeds)" + (" (privileged: reads the oracle)" if ex.get("privileged") else ""),
        "",
        f"{s['n_episodes']} episodes: mean score {s['mean_score']:.1f}, success {100 * s['success_rate']:.0f}%, "
        f"mean steps {s['mean_steps']:.2f}; stopped: " + ", ".join(f"{k} {v}" for k, v in s["stopped"].items()) + ".",
        "",
    ]
    failures = [["-" if r["keypoint"] is None else r["keypoint"], r["reason"], r["count"]] for r in s["failures"]]
    out += markdown_table(["failed keypoint", "reason", "count"], failures or [["-", "(no execution failures)", 0]])
    if s["failures"]:
        out += ["", "Failures by keypoint and stage (`-`: returning home after the action):", "",
                *_by_keypoint("failed keypoint", s["failure_classes"], "reason_class")]
    if s.get("landed"):
        out += ["", "What each keypoint landed on when chosen (the task's object nearest it within "
                f"{100 * LANDING_RADIUS_M:.0f} cm; counts over all steps):", "",
                *_by_keypoint("keypoint", s["landed"], "role")]
    episodes = [[e["seed"], f"{e['score']:.1f}", "yes" if e["success"] else "no", e["stopped"], _steps_text(e["steps"])]
                for e in ex["episodes"]]
    return out + ["", *markdown_table(["seed", "score", "success", "stopped", "steps: failed keypoint / reason"], episodes)]


def render_markdown(result: Mapping[str, Any]) -> str:
    """``diagnose.md`` of a :func:`cliport6d.diagnose.diagnose` result."""
    off = result["offline"]
    seq = off["aggregate"]["sequence"]
    ck = result["checkpoint"]
    mode = result["mode"]
    out = [
        f"# Diagnosis: {result['task']} ({result['split']}, {result['n_demos']} demos)",
        "",
        f"Checkpoint `{ck['path']}` (model {ck['model']}, step {ck['step']}, trained on {ck['n_demos']} demos); "
        f"mode {mode.get('name', '?')}: {result['grid']['shape'][0]} x {result['grid']['shape'][1]} cells of "
        f"{result['grid']['pixel_size_mm']:.3f} mm, {mode['n_rotations']} yaw bins"
        + (f", {mode['roll_pitch_bins']} roll / pitch bins" if mode.get("sixdof") else "") + ".",
        "",
        "## Offline: greedy prediction vs the labels, per keypoint index k",
        "",
        f"{seq['n_steps']} demo steps. Greedy decoding as evaluation runs it; TF rows: teacher-forced decode (each "
        "keypoint's query at its labelled predecessor, heads at the labelled cell). Distances are Euclidean; "
        "'within n cells' is the Chebyshev distance; a labelled keypoint the decode did not reach counts as a miss "
        "in every percentage. Heatmap rows: the labelled cell's probability and rank (1 = the argmax) in the pick "
        "heatmap (k=0) or the greedy transport volume at the labelled rotation (k>0).",
        "",
        keypoint_table(off["aggregate"]),
        "",
        f"Sequence length: predicted = labelled in {100 * seq['length_exact']:.0f}% of steps; "
        f"mean predicted {seq['mean_pred_length']:.2f} vs labelled {seq['mean_label_length']:.2f}; "
        "predicted - labelled: " + ", ".join(f"{e}: {c}" for e, c in seq["length_error_counts"].items()) + ".",
    ]
    if result.get("execution") is not None:
        out += _execution_lines(result["execution"])
    return "\n".join(out) + "\n"


def summary_lines(result: Mapping[str, Any]) -> list[str]:
    """A few lines for the terminal: per keypoint the headline errors, then the execution."""
    lines = []
    for k, e in result["offline"]["aggregate"]["per_keypoint"].items():
        m = e["metrics"]

        def get(name: str, field: str, scale: float = 1.0, fmt: str = ".2f") -> str:
            return "-" if name not in m else format(scale * m[name][field], fmt)

        lines.append(f"k={k}: n={e['n_labelled']} missing={e['n_missing']} cell err {get('cell_dist', 'mean')} cells "
                     f"({get('cell_dist_mm', 'mean', fmt='.1f')} mm), within 1 cell {get('within_1', 'frac', 100, '.0f')}%, "
                     f"yaw exact {get('yaw_exact', 'frac', 100, '.0f')}%, rot exact {get('rot_exact', 'frac', 100, '.0f')}%, "
                     f"heatmap rank median {get('heatmap_rank', 'median', fmt='.0f')}, "
                     f"TF within 1 cell {get('tf_within_1', 'frac', 100, '.0f')}%")
    seq = result["offline"]["aggregate"]["sequence"]
    lines.append(f"sequence length exact {100 * seq['length_exact']:.0f}% ({seq['n_steps']} steps)")
    ex = result.get("execution")
    if ex is not None:
        s = ex["summary"]
        top = ", ".join(f"k={r['keypoint']} {r['reason']} x{r['count']}" for r in s["failures"][:5]) or "none"
        lines.append(f"execution: score {s['mean_score']:.1f}, success {100 * s['success_rate']:.0f}% "
                     f"over {s['n_episodes']} episodes; failures: {top}")
    return lines

"""Evaluation reports: the JSON metrics, a Markdown table and plots, written into a folder.

Every file is written atomically (temporary file and rename,
:func:`ycb_tools.files.write_bytes_atomic`), the JSON last, so a report folder whose JSON
exists is complete. Plots use matplotlib's Agg canvas on a standalone ``Figure`` (no pyplot, no
change to the process's matplotlib backend); matplotlib is imported only when a report is
written.

Conventions: distances in metres (thresholds 0..0.1 m on the pose plots), percentages 0..100,
class ids 1-based.
"""

from __future__ import annotations

import io
import json
import logging
from collections.abc import Collection, Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, cast

import numpy as np

from ycb_eval.pose_metrics import (
    ALL_KEY,
    AUC_MAX_THRESHOLD,
    PoseRecord,
    accuracy_curve,
    auc,
    format_rotation_table,
    format_table,
)
from ycb_tools import registry
from ycb_tools.files import write_bytes_atomic

if TYPE_CHECKING:
    from matplotlib.colors import ListedColormap

logger = logging.getLogger(__name__)

METRICS_JSON = "metrics.json"
REPORT_MD = "report.md"
RECORDS_JSON = "records.json"
ACCURACY_ADD_S_PNG = "accuracy_add_s.png"
ACCURACY_ADD_OR_S_PNG = "accuracy_add_or_s.png"
SYMMETRY_JSON = "symmetry.json"
SYMMETRY_TITLE = "YCB-Video symmetry evaluation"
PR_PNG = {"reflection": "pr_reflection.png", "rotation": "pr_rotation.png"}


def _json_bytes(data: Mapping) -> bytes:
    return (json.dumps(data, indent=1, allow_nan=False) + "\n").encode()


def _out_dir(out_dir: str | Path) -> Path:
    out = Path(out_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise OSError(f"{out}: cannot create the report folder ({e.strerror or e})") from None
    return out


def _figure(width: float = 7.0, height: float = 5.0):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height), dpi=100)
    FigureCanvasAgg(fig)
    return fig


def _png(fig) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    return buf.getvalue()


def _accuracy_png(
    distances_by_class: Mapping[str, np.ndarray], pooled: np.ndarray, metric: str
) -> bytes:
    """Accuracy (%) against threshold (0..0.1 m): one thin line per class, ALL thick."""
    fig = _figure(8.0, 5.0)
    ax = fig.add_subplot(1, 1, 1)
    from matplotlib import colormaps

    # tab20 is a ListedColormap of 20 RGB tuples; the 21st class repeats one, dashed
    tab20 = cast("ListedColormap", colormaps["tab20"])
    colors = cast(Sequence[tuple[float, float, float]], tab20.colors)
    for i, (name, d) in enumerate(distances_by_class.items()):
        x, y = accuracy_curve(d)
        ax.plot(
            100.0 * x,
            y,
            color=colors[i % 20],
            linestyle="-" if i < 20 else "--",
            linewidth=0.9,
            alpha=0.8,
            label=f"{name} ({auc(d):.1f})",
        )
    x, y = accuracy_curve(pooled)
    ax.plot(100.0 * x, y, color="black", linewidth=2.5, label=f"{ALL_KEY} ({auc(pooled):.1f})")
    ax.set_xlim(0.0, 100.0 * AUC_MAX_THRESHOLD)
    ax.set_ylim(0.0, 100.0)
    ax.set_xlabel("distance threshold (cm)")
    ax.set_ylabel("accuracy (%)")
    ax.set_title(f"{metric} accuracy-threshold curves (AUC in the legend)")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=6, loc="center left", bbox_to_anchor=(1.01, 0.5))
    fig.tight_layout()
    return _png(fig)


def write_pose_report(
    out_dir: str | Path,
    summary: Mapping[str, Mapping],
    records: Sequence[PoseRecord],
    symmetric_ids: Collection[int],
    class_names: Sequence[str] | None = None,
    title: str = "YCB-Video pose evaluation",
) -> dict[str, Path]:
    """Write ``metrics.json`` (the summary), ``report.md`` (title,
    :func:`~ycb_eval.pose_metrics.format_table` and
    :func:`~ycb_eval.pose_metrics.format_rotation_table`), ``records.json`` (every instance:
    frame, class, ADD and ADD-S in metres, the rotation error in degrees and the control's ADD
    and ADD-S, null when missed or not measured), ``accuracy_add_s.png`` and
    ``accuracy_add_or_s.png`` (accuracy-threshold curves 0..0.1 m, ALL and each class).

    Args:
        out_dir: the report folder (created).
        summary: :func:`~ycb_eval.pose_metrics.summarize` of ``records``.
        records: one per GT instance (distances in metres, inf = missed).
        symmetric_ids: 1-based class ids scored with ADD-S in ADD(-S).
        class_names: names of class ids 1..len; None: the YCB-Video registry.

    Returns:
        File name -> path of each file written.
    """
    records = list(records)
    if not records:
        raise ValueError("records is empty")
    names = class_names or registry.CLASS_NAMES
    out = _out_dir(out_dir)
    symmetric = set(int(i) for i in symmetric_ids)
    by_class: dict[int, list[PoseRecord]] = {}
    for r in records:
        by_class.setdefault(int(r.class_id), []).append(r)

    def label(cid: int) -> str:
        return names[cid - 1] if 1 <= cid <= len(names) else f"class_{cid}"

    def add_or_s(rs: Sequence[PoseRecord]) -> np.ndarray:
        return np.array([r.add_s if r.class_id in symmetric else r.add for r in rs])

    add_s = {label(c): np.array([r.add_s for r in by_class[c]]) for c in sorted(by_class)}
    mixed = {label(c): add_or_s(by_class[c]) for c in sorted(by_class)}
    files = {
        ACCURACY_ADD_S_PNG: _accuracy_png(add_s, np.array([r.add_s for r in records]), "ADD-S"),
        ACCURACY_ADD_OR_S_PNG: _accuracy_png(mixed, add_or_s(records), "ADD(-S)"),
    }
    sym_names = ", ".join(label(c) for c in sorted(symmetric)) or "none"
    md = (
        f"# {title}\n\n"
        f"{len(records)} GT instances; AUC of accuracy over thresholds 0-10 cm (%); "
        f"ALL pools every instance, MEAN averages the classes; ADD(-S) uses ADD-S for: "
        f"{sym_names}.\n\n{format_table(summary)}\n"
        "Rotation and the random-rotation control: ADD AUC and the rotation errors over the "
        "classes outside that list; the control puts a uniformly random rotation (fixed seed) "
        "at each estimated translation and scores it alike.\n\n"
        f"{format_rotation_table(summary)}"
    )
    files[REPORT_MD] = md.encode()
    files[RECORDS_JSON] = _json_bytes({"instances": [_record(r, label) for r in records]})
    files[METRICS_JSON] = _json_bytes(summary)  # last: its presence means the report is complete
    return _write_all(out, files)


def _record(r: PoseRecord, label) -> dict:
    """One instance for ``records.json``: distances in metres and the rotation error in
    degrees, null when missed (or, for the rotation and the control, not measured)."""

    def value(x: float) -> float | None:
        return float(x) if np.isfinite(x) else None

    return {
        "frame": r.frame,
        "class_id": int(r.class_id),
        "name": label(int(r.class_id)),
        "add": value(r.add),
        "add_s": value(r.add_s),
        "rotation_deg": value(r.rotation_deg),
        "control_add": value(r.control_add),
        "control_add_s": value(r.control_add_s),
    }


def _write_all(out: Path, files: Mapping[str, bytes]) -> dict[str, Path]:
    written = {}
    for name, data in files.items():
        path = out / name
        write_bytes_atomic(path, data)
        written[name] = path
        logger.info("wrote %s", path)
    return written


def _released(summary: Mapping | None, kind: str) -> Mapping | None:
    return ((summary or {}).get("conventions") or {}).get("released", {}).get(kind)


def _pr_png(kind: str, entry: Mapping, baseline: Mapping | None, released: Sequence = ()) -> bytes:
    """Precision against recall of one symmetry type, the baseline dashed; ``released``:
    (label, entry, line style) of extra curves (the released convention's)."""
    fig = _figure(6.0, 5.0)
    ax = fig.add_subplot(1, 1, 1)
    series = [("predictor", entry, "-")]
    if baseline is not None:
        series.append(("geometric baseline", baseline, "--"))
    series += [s for s in released if s[1] is not None]
    for name, e, style in series:
        curve = e.get("curve", {})
        recall, precision = curve.get("recall", []), curve.get("precision", [])
        text = f"{name}: AP {e['ap']:.3f}, best F1 {e['best_f1']:.3f}"
        if len(recall):
            ax.step(
                [0.0, *recall],
                [precision[0], *precision],
                where="post",
                linestyle=style,
                label=text,
            )
        else:
            ax.plot([], [], linestyle=style, label=f"{text} (no predictions)")
    ax.set_xlim(0.0, 1.0)
    ax.set_ylim(0.0, 1.02)
    ax.set_xlabel("recall")
    ax.set_ylabel("precision")
    ax.set_title(f"{kind} symmetries: precision-recall over confidence")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8, loc="lower left")
    fig.tight_layout()
    return _png(fig)


def _pct(x: float) -> str:
    return f"{100.0 * x:.1f}"


def _type_rows(who: str, summary: Mapping) -> list[str]:
    rows = []
    for kind in PR_PNG:
        e = summary.get(kind)
        if e is None:
            continue
        rows.append(
            f"| {who} | {kind} | {_pct(e['ap'])} | {_pct(e['best_f1'])} | "
            f"{_pct(e['precision'])} | {_pct(e['recall'])} | {e.get('num_gt', '-')} | "
            f"{e.get('num_predictions', '-')} |"
        )
    return rows


_TYPE_HEAD = [
    "| method | type | AP | best F1 | P at best F1 | R at best F1 | GT | predictions |",
    "|---|---|---|---|---|---|---|---|",
]


def _class_table(per_class: Mapping[str, Mapping]) -> list[str]:
    lines = [
        "| class | objects | reflection GT | reflection AP | reflection best F1 | rotation GT "
        "| rotation AP | rotation best F1 |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for name, c in per_class.items():
        cells = [str(c.get("objects", 0))]
        for kind in PR_PNG:
            e = c[kind]
            scored = e["num_gt"] or e["num_predictions"]
            ap, f1 = (_pct(e["ap"]), _pct(e["best_f1"])) if scored else ("-", "-")
            cells += [str(e["num_gt"]), ap, f1]
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return lines


def format_symmetry_report(
    summary: Mapping, baseline_summary: Mapping | None = None, title: str = SYMMETRY_TITLE
) -> str:
    """Markdown of a symmetry summary: the headline per-type table, then for each convention
    of ``summary["conventions"]`` the per-type table and the per-class tables (predictor, and
    baseline when given). Figures in %."""
    who = [("predictor", summary)]
    if baseline_summary is not None:
        who.append((str(baseline_summary.get("name", "baseline")), baseline_summary))
    threshold = summary.get("error_threshold")
    head = f"; dense-error threshold {threshold:.3f}" if threshold is not None else ""
    lines = [f"# {title}", ""]
    if "objects" in summary:
        lines += [f"{summary['objects']} objects, {summary.get('skipped', 0)} skipped.", ""]
    lines += [f"## Headline (paper normaliser and matching{head})", "", *_TYPE_HEAD]
    for name, s in who:
        lines += _type_rows(name, s)
    for convention, c in (summary.get("conventions") or {}).items():
        lines += [
            "",
            f"## Convention: {convention}",
            "",
            f"Threshold {c['error_threshold']:.3f}; normaliser: {c.get('normaliser', '?')}; "
            f"rotation angles: {c.get('rotation_angles', '?')}; matching: "
            f"{c.get('matching', '?')}.",
            "",
            *_TYPE_HEAD,
        ]
        for name, s in who:
            conv = (s.get("conventions") or {}).get(convention)
            if conv is not None:
                lines += _type_rows(name, conv)
        for name, s in who:
            conv = (s.get("conventions") or {}).get(convention)
            if conv is not None and conv.get("per_class"):
                lines += ["", f"Per class, {name} ({convention}):", ""]
                lines += _class_table(conv["per_class"])
    return "\n".join(lines) + "\n"


def write_symmetry_report(
    out_dir: str | Path,
    summary: Mapping[str, Mapping],
    baseline_summary: Mapping | None = None,
    title: str = SYMMETRY_TITLE,
) -> dict[str, Path]:
    """Write ``metrics.json`` and ``symmetry.json`` (the same data: the summary, with the
    baseline's under ``"baseline"`` when given), ``report.md``
    (:func:`format_symmetry_report`) and ``pr_reflection.png`` / ``pr_rotation.png`` (the
    headline curves with the baseline's, and the released convention's when the summary has
    it). The file names ``metrics.json`` / ``report.md`` are those of a pose report: give
    each its own folder.

    Args:
        out_dir: the report folder (created).
        summary: :func:`~ycb_eval.symmetry_eval.symmetry_summary` (possibly with extra keys,
            e.g. :meth:`~symmetrynet.evaluate.SymmetryEvaluation.summary`'s
            ``"conventions"``).
        baseline_summary: the same for the baseline, or None.
        title: the report's heading.

    Returns:
        File name -> path of each file written.
    """
    out = _out_dir(out_dir)
    files = {}
    for kind, name in PR_PNG.items():
        if kind not in summary:
            raise ValueError(f"summary has no {kind!r} entry")
        released = [
            ("predictor (released)", _released(summary, kind), ":"),
            ("geometric baseline (released)", _released(baseline_summary, kind), "-."),
        ]
        files[name] = _pr_png(kind, summary[kind], (baseline_summary or {}).get(kind), released)
    data = dict(summary)
    if baseline_summary is not None:
        data["baseline"] = dict(baseline_summary)
    files[REPORT_MD] = format_symmetry_report(summary, baseline_summary, title).encode()
    files[SYMMETRY_JSON] = _json_bytes(data)
    files[METRICS_JSON] = _json_bytes(data)  # last: its presence means the report is complete
    return _write_all(out, files)

"""The evaluation report folder: ``report.md``, ``scores.json`` and PNG plots (matplotlib,
Agg canvas, no pyplot state): recall vs threshold curves of VSD / MSSD / MSPD, the time per
image by stage, and a gallery of overlays of the best and worst frames."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any, Sequence

import numpy as np

STAGES = ("discovery", "orientation", "registration")


def _figure(w: float, h: float):
    try:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
    except ImportError as exc:  # pragma: no cover - core dependency
        raise ImportError("the evaluation report needs matplotlib: pip install matplotlib==3.11.2") from exc
    fig = Figure(figsize=(w, h), dpi=100)
    FigureCanvasAgg(fig)
    return fig


def _f(x: float, nd: int = 3) -> str:
    return "n/a" if x is None or (isinstance(x, float) and not math.isfinite(x)) else f"{x:.{nd}f}"


def plot_recall_curves(scores: Any, path: str | Path, title: str = "") -> None:
    """Recall vs threshold for VSD (mean over taus), MSSD (x diameter) and MSPD (px @ 640)."""
    fig = _figure(12, 3.6)
    names = (("vsd", "VSD", scores.ar_vsd), ("mssd", "MSSD", scores.ar_mssd), ("mspd", "MSPD", scores.ar_mspd))
    for k, (key, name, ar) in enumerate(names):
        ax = fig.add_subplot(1, 3, k + 1)
        c = scores.curves[key]
        if np.all(np.isnan(c.recalls)):
            ax.text(0.5, 0.5, "not computed", ha="center", va="center", transform=ax.transAxes)
        else:
            ax.plot(c.thresholds, c.recalls, marker="o")
        ax.set_ylim(0, 1.02)
        ax.set_xlabel(c.unit)
        ax.set_ylabel("recall")
        ax.set_title(f"{name}: AR {_f(ar)}")
        ax.grid(alpha=0.3)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path)


def plot_time_breakdown(mean_timings_s: dict, path: str | Path, title: str = "") -> None:
    """Bar chart of the mean seconds per image of each stage, and the rest of the total."""
    fig = _figure(6, 3.6)
    ax = fig.add_subplot(1, 1, 1)
    vals = [float(mean_timings_s.get(s, 0.0)) for s in STAGES]
    total = float(mean_timings_s.get("total", sum(vals)))
    labels = list(STAGES) + ["other", "total"]
    vals += [max(0.0, total - sum(vals)), total]
    bars = ax.bar(labels, vals, color=["tab:blue", "tab:orange", "tab:green", "tab:gray", "black"])
    for b, v in zip(bars, vals):
        ax.text(b.get_x() + b.get_width() / 2, v, f"{v:.2f}", ha="center", va="bottom", fontsize=8)
    ax.set_ylabel("seconds per image (mean)")
    ax.set_title(title or "time per image by stage")
    fig.tight_layout()
    fig.savefig(path)


def plot_gallery(panels: Sequence[tuple[str, np.ndarray]], path: str | Path) -> None:
    """One row per panel: (title, (H, W, 3) uint8 image)."""
    if not panels:
        return
    h, w = panels[0][1].shape[:2]
    width = 12.0
    fig = _figure(width, len(panels) * (width * h / w + 0.4))
    for k, (title, img) in enumerate(panels):
        if img.ndim != 3 or img.shape[2] != 3:
            raise ValueError(f"gallery image {k} must have shape (H, W, 3), got {img.shape}")
        ax = fig.add_subplot(len(panels), 1, k + 1)
        ax.imshow(img)
        ax.set_title(title, fontsize=9)
        ax.axis("off")
    fig.tight_layout()
    fig.savefig(path)


def _breakdown_rows(d: dict) -> list[str]:
    rows = ["| | targets | AR | AR_VSD | AR_MSSD | AR_MSPD |", "|---|---|---|---|---|---|"]
    for k, b in d.items():
        if b.n_targets == 0:  # the toolkit scores an empty subset 0; say it is empty instead
            rows.append(f"| {k} | 0 | n/a | n/a | n/a | n/a |")
            continue
        rows.append(f"| {k} | {b.n_targets} | {_f(b.ar)} | {_f(b.ar_vsd)} | {_f(b.ar_mssd)} | {_f(b.ar_mspd)} |")
    return rows


def summary_dict(result: Any) -> dict:
    """JSON-able headline numbers of an ``EvalResult``."""
    s, e = result.scores, result.errors
    seg = result.segmentation
    return {
        "dataset": result.dataset, "method": result.label,
        "ar": s.ar, "ar_vsd": s.ar_vsd, "ar_mssd": s.ar_mssd, "ar_mspd": s.ar_mspd,
        "map": result.map, "ap50": seg.ap50 if seg is not None else None, "segmentation_note": result.segmentation_note,
        "n_targets": s.n_targets, "n_estimates": s.n_estimates, "n_images": len(result.images),
        "seconds_per_image": result.mean_timings_s, "onboarding_s": result.onboarding_s,
        "errors": dict(vars(e)),
        "per_object": {str(k): dict(vars(v)) for k, v in s.per_object.items()},
        "per_visibility": {k: dict(vars(v)) for k, v in s.per_visibility.items()},
        "per_image": [dict(vars(im)) for im in result.images],
        "notes": list(result.notes),
    }


def _json_safe(x):
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, dict):
        return {str(k): _json_safe(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_json_safe(v) for v in x]
    if isinstance(x, (np.floating, np.integer)):
        return _json_safe(x.item())
    if isinstance(x, np.ndarray):
        return _json_safe(x.tolist())
    return x


def markdown_report(result: Any, plots: dict[str, str]) -> str:
    """The text of ``report.md``; ``plots`` maps a kind to a file name beside it."""
    s, e, t = result.scores, result.errors, result.mean_timings_s
    seg = result.segmentation
    L = [f"# {result.label} on {result.dataset} ({result.config.split})", ""]
    L += ["| AR | AR_VSD | AR_MSSD | AR_MSPD | mAP (segm) | AP50 | valid GT | estimates (top-n) | images | s / image |",
          "|---|---|---|---|---|---|---|---|---|---|",
          f"| {_f(s.ar)} | {_f(s.ar_vsd)} | {_f(s.ar_mssd)} | {_f(s.ar_mspd)} | {_f(result.map)} | "
          f"{_f(seg.ap50) if seg is not None and seg.ap50 >= 0 else 'n/a'} | {s.n_targets} | {s.n_estimates} | "
          f"{len(result.images)} | {_f(t.get('total', float('nan')), 2)} |", ""]
    if result.segmentation_note:
        L += [f"Segmentation: {result.segmentation_note}.", ""]
    L += ["## Pose errors of matched instances", "",
          f"A valid GT instance is matched when the estimate assigned to it (BOP19 top-n per object, greedy by score) "
          f"has MSSD < 0.5 x diameter. {e.n_matched} of {e.n_valid_gt} valid GT instances matched "
          f"({e.n_with_estimate} got an estimate).", "",
          "| MSSD mean (mm) | MSSD median (mm) | MSSD median (x diam.) | MSPD median (px) | "
          "viewpoint err. template mean / median (deg) | viewpoint err. pose mean / median (deg) |",
          "|---|---|---|---|---|---|",
          f"| {_f(e.mssd_mm_mean, 1)} | {_f(e.mssd_mm_median, 1)} | {_f(e.mssd_frac_median)} | {_f(e.mspd_px_median, 1)} | "
          f"{_f(e.viewpoint_template_deg_mean, 1)} / {_f(e.viewpoint_template_deg_median, 1)} | "
          f"{_f(e.viewpoint_pose_deg_mean, 1)} / {_f(e.viewpoint_pose_deg_median, 1)} |", "",
          "Viewpoint error: angle between the viewing directions (camera -> object centre, model frame) of the "
          "chosen template (or the estimated pose) and the GT pose, minimised over the object's symmetries.", ""]
    if result.instance_errors and len(result.instance_errors) <= 30:
        L += ["| scene | im | obj | gt | visib | score | MSSD mm | MSSD x diam. | MSPD px | vp template deg | vp pose deg | matched |",
              "|---|---|---|---|---|---|---|---|---|---|---|---|"]
        for r in result.instance_errors:
            L.append(f"| {r.scene_id} | {r.im_id} | {r.obj_id} | {r.gt_index} | {_f(r.visib_fract, 2)} | {_f(r.score)} | "
                     f"{_f(r.mssd_mm, 1)} | {_f(r.mssd_frac)} | {_f(r.mspd_px, 1)} | {_f(r.viewpoint_template_deg, 1)} | "
                     f"{_f(r.viewpoint_pose_deg, 1)} | {'yes' if r.matched else 'no'} |")
        L.append("")
    L += ["## Per object", ""] + _breakdown_rows({f"obj {k}": v for k, v in s.per_object.items()}) + [""]
    L += ["## Per visibility bucket (GT visib_fract)", ""] + _breakdown_rows(s.per_visibility) + [""]
    L += ["## Time per image by stage (mean seconds)", "",
          "| discovery | orientation | registration | total |", "|---|---|---|---|",
          f"| {_f(t.get('discovery', float('nan')))} | {_f(t.get('orientation', float('nan')))} | "
          f"{_f(t.get('registration', float('nan')))} | {_f(t.get('total', float('nan')))} |", "",
          f"Onboarding: {_f(result.onboarding_s, 1)} s ({result.onboarding_cache_hits} template sets from the cache). "
          "Times are wall-clock on the machine that ran the evaluation; image reading is not counted.", ""]
    if result.images and len(result.images) <= 100:
        L += ["## Per image", "", "| scene | im | estimates | recall | mean MSSD x diam. | total s | note |",
              "|---|---|---|---|---|---|---|"]
        for im in result.images:
            L.append(f"| {im.scene_id} | {im.im_id} | {im.num_estimates} | {_f(im.recall)} | {_f(im.mean_mssd_frac)} | "
                     f"{_f(im.total_s, 2)} | {im.note} |")
        L += ["", "Per-image recall: mean of AR_MSSD and AR_MSPD over the image's valid GT instances.", ""]
    if plots:
        L += ["## Plots", ""]
        for kind, name in plots.items():
            L += [f"![{kind}]({name})", ""]
    if result.notes:
        L += ["## Notes", ""] + [f"- {n}" for n in result.notes] + [""]
    files = ", ".join(f"`{Path(v).name}`" for k, v in result.files.items()) if result.files else ""
    if files:
        L += [f"Files: {files}", ""]
    L += ["## Config", "", "```json", json.dumps(_json_safe(result.settings), indent=2, sort_keys=True), "```", ""]
    return "\n".join(L)


def write_report(result: Any, out_dir: str | Path, gallery: Sequence[tuple[str, np.ndarray]] = ()) -> dict[str, str]:
    """Write ``report.md``, ``scores.json``, ``recall_curves.png``, ``time_breakdown.png`` and
    (when ``gallery`` panels are given: (title, (H, W, 3) uint8)) ``gallery.png`` into
    ``out_dir``; returns {kind: path}."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    title = f"{result.label} on {result.dataset}"
    plots = {"recall_curves": "recall_curves.png", "time_breakdown": "time_breakdown.png"}
    plot_recall_curves(result.scores, out / plots["recall_curves"], title)
    plot_time_breakdown(result.mean_timings_s, out / plots["time_breakdown"], title)
    if gallery:
        plots["gallery"] = "gallery.png"
        plot_gallery(gallery, out / plots["gallery"])
    files = {k: str(out / v) for k, v in plots.items()}
    (out / "scores.json").write_text(json.dumps(_json_safe(summary_dict(result)), indent=2), encoding="utf-8")
    files["scores"] = str(out / "scores.json")
    (out / "report.md").write_text(markdown_report(result, plots), encoding="utf-8")
    files["report"] = str(out / "report.md")
    return files

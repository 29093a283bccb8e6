"""Figures of `rulebook eval` (matplotlib, PNG): the paper's Fig. 2 and Fig. 3 and violations per fog level.

Data flow: run folders' metrics.jsonl -> `training_losses` (Fig. 3: total / perception / rulebook
loss per epoch, one line per run, coloured by setting); a held-out scene rendered once and detected
by the starting and the fine-tuned detector -> `detections_before_after` (Fig. 2: ground truth in
black, detections in green); evaluate.summarize's table -> `violations_per_fog` (one panel per rule
and the total: mean per episode with 95% CI against fog density, one line per setting).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # files only, never a window
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

COLORS = {"pretrained": "tab:gray", "pc": "tab:blue", "rb": "tab:red", "mix": "tab:purple",
          "control": "tab:orange", "ground-truth": "black", "perfect-boxes": "tab:green"}


def training_losses(runs: Sequence[tuple[str, str, list[dict]]], path: Path) -> Path:
    """runs: (label, setting, metrics rows) -> three panels of loss per epoch."""
    fig, axes = plt.subplots(1, 3, figsize=(12, 3.4))
    for ax, key, title in zip(axes, ("loss_total", "loss_pc", "loss_rb"),
                              ("Total loss", "Perception loss", "Rulebook loss")):
        for label, setting, rows in runs:
            ax.plot([r["epoch"] for r in rows], [r[key] for r in rows], color=COLORS.get(setting),
                    alpha=0.8, label=label)
        ax.set_title(title)
        ax.set_xlabel("epoch")
    axes[0].set_ylabel("weighted negative log-likelihood")
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=min(len(labels), 9), fontsize=7)
    fig.tight_layout(rect=(0, 0.12, 1, 1))
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _draw(ax, image: np.ndarray, gt_boxes: np.ndarray, det_boxes: np.ndarray, title: str) -> None:
    ax.imshow(image, interpolation="nearest")
    for boxes, color, width in ((gt_boxes, "black", 1.6), (det_boxes, "lime", 1.0)):
        for x0, x1, y0, y1 in np.asarray(boxes).reshape(-1, 4):
            ax.add_patch(plt.Rectangle((x0, y0), x1 - x0, y1 - y0, fill=False, color=color, lw=width))
    ax.set_title(title, fontsize=9)
    ax.axis("off")


def detections_before_after(image: np.ndarray, gt_boxes: np.ndarray, before: np.ndarray, after: np.ndarray,
                            path: Path, titles: tuple[str, str] = ("before fine-tuning", "after fine-tuning")) -> Path:
    """Fig. 2: the same frame with ground truth (black) and each detector's boxes (green)."""
    fig, axes = plt.subplots(1, 2, figsize=(7, 3.6))
    _draw(axes[0], image, gt_boxes, before, titles[0])
    _draw(axes[1], image, gt_boxes, after, titles[1])
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def violations_per_fog(summary: dict, path: Path) -> Path:
    """Mean violation per episode (95% seed-level bootstrap CI) of each rule, the total and the collision
    rate against fog density, one series per arm (stats.summarize_cells' layout)."""
    metrics = [*summary["rules"], "total", "collision_rate"]
    fogs = [float(f) for f in summary["fog"]]
    arms = list(dict.fromkeys(a for per in summary["fog"].values() for a in per["arms"]))
    fig, axes = plt.subplots(1, len(metrics), figsize=(3.0 * len(metrics), 3.2), squeeze=False)
    for ax, metric in zip(axes[0], metrics):
        for k, arm in enumerate(arms):
            rows = [summary["fog"][f"{f:g}"]["arms"].get(arm) for f in fogs]
            pts = [(f, r[metric]["est"], *r[metric]["ci"]) for f, r in zip(fogs, rows) if r is not None]
            pts = np.array([[np.nan if v is None else v for v in p] for p in pts], dtype=np.float64).reshape(-1, 4)
            x = pts[:, 0] + (k - len(arms) / 2) * 0.8  # side by side, not on top
            est, lo, hi = pts[:, 1], pts[:, 2], pts[:, 3]
            ax.errorbar(x, est, yerr=[np.nan_to_num(est - lo), np.nan_to_num(hi - est)], marker="o", ms=3,
                        capsize=2, color=COLORS.get(arm), label=arm)
        ax.set_title(metric.replace("_", " "), fontsize=9)
        ax.set_xlabel("fog density")
        ax.set_xticks(fogs)
    axes[0][0].set_ylabel("mean per episode")
    axes[0][0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path

"""Every figure the project draws, and the one place matplotlib is set up (pure: matplotlib is imported
when a figure is drawn, with the Agg backend, so nothing here needs a display)."""
from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np


def pyplot():
    """matplotlib.pyplot on the Agg backend (files, no display): what every figure here draws with."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def frame_strip(frames: list[np.ndarray], columns: int = 10, scale: int = 2) -> np.ndarray:
    """Tile frames row-major into one image, `columns` per row, each upscaled `scale` times (1 px gaps)."""
    h, w, _ = frames[0].shape
    rows = math.ceil(len(frames) / columns)
    sh, sw = h * scale, w * scale
    canvas = np.full((rows * (sh + 1) - 1, columns * (sw + 1) - 1, 3), 255, np.uint8)
    for i, frame in enumerate(frames):
        r, c = divmod(i, columns)
        big = frame.repeat(scale, axis=0).repeat(scale, axis=1)
        canvas[r * (sh + 1): r * (sh + 1) + sh, c * (sw + 1): c * (sw + 1) + sw] = big
    return canvas


def gaze_panels(panels: dict[str, list[np.ndarray]], path: Path, title: str, columns: int | None = None,
                table_xy=(0.0, 0.0)) -> None:
    """Heat maps (log counts) of gaze points on the table plane (x, y), one titled panel each, `columns`
    to a row (all in one row by default), the table top outlined."""
    plt = pyplot()

    columns = columns or len(panels)
    rows = -(-len(panels) // columns)
    fig, axes = plt.subplots(rows, columns, figsize=(3.2 * columns, 3.0 * rows), squeeze=False)
    extent = (table_xy[0] - 1.5, table_xy[0] + 1.5, table_xy[1] - 1.5, table_xy[1] + 1.5)
    for ax in axes.flat[len(panels):]:
        ax.set_axis_off()
    for ax, (name, points) in zip(axes.flat, panels.items()):
        points = np.array(points).reshape(-1, 2)
        hist, _, _ = np.histogram2d(points[:, 0], points[:, 1], bins=40, range=[extent[:2], extent[2:]])
        ax.imshow(np.log1p(hist.T), origin="lower", extent=extent, cmap="magma")
        ax.plot([-0.4, 0.4, 0.4, -0.4, -0.4], [-0.4, -0.4, 0.4, 0.4, -0.4], "c-", lw=0.8)   # the table top
        ax.set_title(name, fontsize=9)
        ax.set_xlabel("x (m)", fontsize=8)
        ax.set_ylabel("y (m)", fontsize=8)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def gaze_figure(panels: list[tuple[str, np.ndarray | None, np.ndarray, float]], title: str, path: Path) -> None:
    """One column per (name, share of steps each pixel was in the crop, option frequencies, their KL from
    uniform): the heat map over the histogram (the uniform level dashed)."""
    plt = pyplot()

    fig, axes = plt.subplots(2, len(panels), figsize=(2.6 * len(panels), 5.4), squeeze=False)
    for i, (name, seen, freq, kl) in enumerate(panels):
        if seen is not None:
            axes[0, i].imshow(seen, cmap="magma", vmin=0, vmax=1)
        axes[0, i].set_title(name, fontsize=9)
        axes[0, i].axis("off")
        axes[1, i].bar(np.arange(len(freq)), freq, color="tab:blue")
        axes[1, i].axhline(1 / len(freq), color="grey", lw=0.8, ls="--")
        axes[1, i].set_title(f"KL from uniform {kl:.2f}", fontsize=8)
        axes[1, i].set_xlabel("sensory option", fontsize=8)
    axes[0, 0].set_ylabel("share of steps in view")
    axes[1, 0].set_ylabel("frequency")
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def learning_curves(folder: Path, panels, out: Path) -> Path | None:
    """A trainer's learning curves from `folder`/updates.csv (one subplot per panel: ({column: label},
    title)) and the collected episodes' returns from episodes.csv beside it; None without updates."""
    path = folder / "updates.csv"
    if not path.exists():
        return None
    rows = list(csv.DictReader(open(path)))
    if not rows:
        return None
    episodes = list(csv.DictReader(open(folder / "episodes.csv"))) if (folder / "episodes.csv").exists() else []
    plt = pyplot()
    fig, axes = plt.subplots(1, len(panels) + 1, figsize=(4 * (len(panels) + 1), 3.2), squeeze=False)
    axes = axes[0]
    x = np.array([float(r["update"]) for r in rows])
    for ax, (keys, title) in zip(axes, panels):
        for key, label in keys.items():
            y = np.array([float(r[key]) if r.get(key) not in ("", None) else np.nan for r in rows])
            if np.isfinite(y).any():
                ax.plot(x, y, lw=0.8, label=label)
        if len(keys) > 1:
            ax.legend(fontsize=7)
        ax.set_title(title)
        ax.set_xlabel("update")
    ax = axes[-1]
    if episodes:
        ax.plot([float(e["agent_step"]) for e in episodes], [float(e["return"]) for e in episodes], "o-", ms=3)
    ax.set_title("episode return (collected)")
    ax.set_xlabel("agent step")
    fig.tight_layout()
    fig.savefig(out, dpi=90)
    plt.close(fig)
    return out

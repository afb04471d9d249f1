"""The report's plots (PNG, written atomically)."""

from __future__ import annotations

from pathlib import Path

from gap_rl.atomic import atomic_write
from gap_rl.grid.report.tables import RANDOM_BANNER, TASK_NAMES, Block


def _plot(block: Block, banner: bool, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4))
    for i, row in enumerate(block.rows):
        xs = list(row.cells)
        color = f"C{i % 10}"
        ax.errorbar(xs, [row.cells[x].mean for x in xs], yerr=[row.cells[x].std for x in xs],
                    marker="o", capsize=3, label=row.label, color=color)
        px = [x for x in xs if row.cells[x].paper]
        if px:
            ax.plot(px, [row.cells[x].paper[0] for x in px], linestyle="--", marker="x", color=color, alpha=0.6)
    ax.set_xlabel("demonstrations")
    ax.set_ylabel("success rate")
    ax.set_ylim(-0.02, 1.02)
    ax.set_xticks(block.columns)
    title = TASK_NAMES.get(block.task, block.task)
    ax.set_title(title + ("\n" + RANDOM_BANNER if banner else ""), fontsize=9 if banner else 11,
                 color="red" if banner else "black")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="best")
    _save(fig, path)


def _save(fig, path: Path) -> None:
    import matplotlib.pyplot as plt

    fig.tight_layout()
    try:
        atomic_write(path, lambda tmp: fig.savefig(tmp, format="png", dpi=120))
    finally:
        plt.close(fig)


def plot_curve(rows: list[dict], task: str, banner: bool, path: Path) -> None:
    """Success against training steps, one line per method (and seed), Wilson 95% bars."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4))
    lines: dict = {}
    for r in rows:
        if r["task"] == task:
            lines.setdefault((r["label"], r["num_demos"], r["seed"]), []).append(r)
    for i, ((label, n, seed), pts) in enumerate(sorted(lines.items(), key=lambda kv: str(kv[0]))):
        pts.sort(key=lambda r: r["step"])
        xs, ys = [r["step"] for r in pts], [r["rate"] for r in pts]
        err = [[y - r["low"] for y, r in zip(ys, pts)], [r["high"] - y for y, r in zip(ys, pts)]]
        ax.errorbar(xs, ys, yerr=err, marker="o", capsize=3, color=f"C{i % 10}",
                    label=f"{label}, {n} demos, seed {seed} ({pts[0]['episodes']} episodes/point)")
    ax.set_xlabel("training steps")
    ax.set_ylabel("success rate")
    ax.set_ylim(-0.02, 1.02)
    ax.set_title(TASK_NAMES.get(task, task) + ": success against training steps"
                 + ("\n" + RANDOM_BANNER if banner else ""), fontsize=9 if banner else 11,
                 color="red" if banner else "black")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="best")
    _save(fig, path)

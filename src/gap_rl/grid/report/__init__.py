"""Tables and plots from a grid's results, in the paper's layout.

``make_report(results_dir)`` reads ``<run-id>/result.json`` files and writes
``report/report.md``, ``report.csv``, ``report.tex`` and ``report/plots/*.png`` (all
atomically). The paper's numbers (configs/paper_results.yaml) go beside ours where a
run's config matches the paper's setting. Modules: :mod:`.loading` (results folder),
:mod:`.tables` (rows and cells), :mod:`.markdown`, :mod:`.csvfile`, :mod:`.latex` and
:mod:`.plots` (renderers).
"""

from __future__ import annotations

from pathlib import Path

from gap_rl.atomic import atomic_write_text
from gap_rl.grid.report.csvfile import render_csv
from gap_rl.grid.report.latex import render_latex
from gap_rl.grid.report.loading import Results, load_paper_results, load_results
from gap_rl.grid.report.markdown import render_markdown
from gap_rl.grid.report.plots import _plot, plot_curve
from gap_rl.grid.report.tables import (
    RANDOM_BANNER, Block, Cell, Row, any_random_init, build_tables, curve_rows, row_label, row_paths,
)

__all__ = ["make_report", "load_results", "build_tables", "RANDOM_BANNER", "load_paper_results", "Results",
           "Block", "Row", "Cell", "row_paths", "row_label", "any_random_init"]


def make_report(results_dir: Path, out_dir: Path | None = None, paper_path: Path | None = None,
                paper_tables: list[str] | None = None, plots: bool = True) -> dict:
    """Write the report files; returns {"files": [...], "blocks": [...], "random_init": bool}."""
    results_dir = Path(results_dir)
    out_dir = Path(out_dir) if out_dir else results_dir / "report"
    res = load_results(results_dir)
    paper = load_paper_results(paper_path)
    if paper_tables is None:
        paper_tables = (res.grid.get("report") or {}).get("paper")
        if isinstance(paper_tables, str):
            paper_tables = [paper_tables]
    blocks = build_tables(res.results, paper, paper_tables)
    banner = any_random_init(res.results)
    title = f"Results: {res.grid.get('name') or results_dir.name}"
    files = [
        atomic_write_text(out_dir / "report.md", render_markdown(res, blocks, banner, title)),
        atomic_write_text(out_dir / "report.csv", render_csv(res, blocks, banner)),
        atomic_write_text(out_dir / "report.tex", render_latex(blocks, banner)),
    ]
    if plots:
        for b in blocks:
            p = out_dir / "plots" / f"success_{b.task}.png"
            _plot(b, banner, p)
            files.append(p)
        curve = curve_rows(res.results)
        for task in sorted({r["task"] for r in curve}):
            p = out_dir / "plots" / f"curve_{task}.png"
            plot_curve(curve, task, banner, p)
            files.append(p)
    return {"files": [str(f) for f in files], "blocks": blocks, "random_init": banner,
            "results": len(res.results), "failed": len(res.failed), "missing": len(res.missing)}

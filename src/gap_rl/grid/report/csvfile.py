"""The report's main tables as CSV."""

from __future__ import annotations

import csv
import io

from gap_rl.grid.report.loading import Results
from gap_rl.grid.report.tables import RANDOM_BANNER


def render_csv(res: Results, blocks, banner: bool) -> str:
    buf = io.StringIO()
    if banner:
        buf.write(f"# {RANDOM_BANNER}\n")
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["task", "row", "method", "backbone", "num_demos", "mean", "std", "n_seeds", "seeds",
                "best", "paper_mean", "paper_std", "paper_table", "random_init"])
    for b in blocks:
        for row in b.rows:
            for col in b.columns:
                cell = row.cells.get(col)
                if cell is None:
                    continue
                p = cell.paper or (None, None, None, None)
                w.writerow([b.task, row.label, row.config.get("method"), row.config.get("backbone"), col,
                            f"{cell.mean:.4f}", f"{cell.std:.4f}", len(cell.values),
                            " ".join(map(str, cell.seeds)), int(col in row.bold),
                            "" if p[0] is None else p[0], "" if p[1] is None else p[1], p[2] or "", int(banner)])
            if row.avg is not None:
                w.writerow([b.task, row.label, row.config.get("method"), row.config.get("backbone"), "avg",
                            f"{row.avg:.4f}", "", "", "", int("avg" in row.bold), "", "", "", int(banner)])
    return buf.getvalue()

"""Tables and plots from a grid's results, in the paper's layout.

``make_report(results_dir)`` reads ``<run-id>/result.json`` files and writes
``report/report.md``, ``report.csv``, ``report.tex`` and ``report/plots/success_<task>.png``
(all atomically). Per task: one block, one row per method variant, one column per demo
count plus Avg; each cell is mean (std) over seeds (population std, ``ddof=0``); the
best mean per column is bold. The paper's numbers (configs/paper_results.yaml) go
beside ours where a run's config matches the paper's setting.
"""

from __future__ import annotations

import csv
import io
import json
import math
import statistics
from collections import Counter, defaultdict
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from gap_rl.atomic import atomic_write, atomic_write_text
from gap_rl.grid.spec import REPO_ROOT, _same, canonical_json, get_path, matches

__all__ = ["make_report", "load_results", "build_tables", "RANDOM_BANNER", "load_paper_results"]

RANDOM_BANNER = "backbone weights: RANDOM INIT — not comparable to the paper"

METHOD_ORDER = ["e2e", "avgpool", "ss", "afa", "policy_pretrain", "gap"]
BACKBONE_ORDER = ["resnet18", "resnet50", "r3m", "r3m_18", "r3m_34", "r3m_50",
                  "dinov2", "dinov2_vits14", "dinov2_vitb14", "vc1", "vc1_vitb", "vc1_vitl"]
BACKBONE_NAMES = {"r3m": "R3M", "r3m_50": "R3M", "dinov2": "DINOv2", "dinov2_vits14": "DINOv2",
                  "vc1": "VC-1", "vc1_vitb": "VC-1", "vc1_vitl": "VC-1 ViT-L",
                  "resnet18": "ResNet-18", "resnet50": "ResNet-50"}
TASK_NAMES = {"can": "Robomimic: Can", "square": "Robomimic: Square", "tool_hang": "Robomimic: Tool Hang",
              "stack_cube": "ManiSkill: StackCube", "lift": "Robomimic: Lift", "pick_cube": "ManiSkill: PickCube"}
# Paths that are columns, seeds or bookkeeping, never what tells two rows apart.
NOT_ROW_PATHS = {"task", "num_demos", "seed", "eval.seed", "data.total_demos"}
TERM_ABBR = {"center": "cen", "spread": "spr", "div": "div"}


# ---------------------------------------------------------------- loading


@dataclass
class Results:
    results: list[dict]
    failed: list[dict]  # error.json records of runs without a result
    missing: list[str]  # run ids the grid lists but that have neither
    stale: list[str]  # result folders not in the grid's current run list
    grid: dict = field(default_factory=dict)


def _read(path: Path):
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return None


def load_results(results_dir: Path) -> Results:
    results_dir = Path(results_dir)
    grid = _read(results_dir / "grid.json") or {}
    listed = grid.get("runs")
    results, failed, stale, seen = [], [], [], set()
    for d in sorted(p for p in results_dir.iterdir() if p.is_dir()):
        if d.name.startswith(("_", ".")) or d.name == "report":
            continue
        res = _read(d / "result.json")
        if listed is not None and d.name not in listed:
            if res is not None:
                stale.append(d.name)
            continue
        if isinstance(res, dict) and res.get("status") == "ok":
            results.append(res)
            seen.add(d.name)
            continue
        err = _read(d / "error.json")
        if err is not None:
            failed.append(err)
            seen.add(d.name)
    missing = [r for r in (listed or []) if r not in seen]
    if listed:  # rows appear in the grid file's order
        pos = {rid: i for i, rid in enumerate(listed)}
        results.sort(key=lambda r: pos.get(r.get("run_id"), len(pos)))
    return Results(results=results, failed=failed, missing=missing, stale=stale, grid=grid)


def load_paper_results(path: Path | None = None) -> dict:
    for cand in [path] if path else [Path.cwd() / "configs" / "paper_results.yaml",
                                     REPO_ROOT / "configs" / "paper_results.yaml"]:
        if cand and Path(cand).is_file():
            return yaml.safe_load(Path(cand).read_text()) or {}
    return {}


# ---------------------------------------------------------------- rows


def _flat(cfg: dict, prefix="") -> dict:
    out = {}
    for k, v in cfg.items():
        if isinstance(v, dict) and v:
            out.update(_flat(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


def _key(v) -> str:
    if isinstance(v, list) and all(isinstance(x, str) for x in v):
        v = sorted(v)
    return canonical_json(v)


def row_paths(results: list[dict]) -> list[str]:
    """Config paths that take more than one value within some (task, demos) cell."""
    per_cell: dict[tuple, dict[str, set]] = defaultdict(lambda: defaultdict(set))
    order: list[str] = []
    for r in results:
        cfg = r["config"]
        cell = (cfg.get("task"), cfg.get("num_demos"))
        flat = _flat(cfg)
        for p, v in flat.items():
            if p not in order:
                order.append(p)
            per_cell[cell][p].add(_key(v))
        for p in order:  # a path absent from some configs also tells rows apart
            if p not in flat:
                per_cell[cell][p].add("<absent>")
    varying = {p for cells in per_cell.values() for p, vals in cells.items() if len(vals) > 1}
    return [p for p in order if p in varying and p not in NOT_ROW_PATHS]


def _bb(name) -> str:
    return BACKBONE_NAMES.get(str(name), str(name))


def base_label(cfg: dict) -> str:
    m, bb = cfg.get("method"), _bb(cfg.get("backbone"))
    pooler = get_path(cfg, "adapter.pooler", None)
    return {
        "e2e": f"E-E ({bb})",
        "ss": f"{bb} + SS",
        "avgpool": f"{bb} + AvgPool",
        "afa": f"AFA ({bb})",
        "gap": f"GAP ({bb})",
        "policy_pretrain": f"{bb} + {str(pooler or 'SS').upper()} + policy pretrain",
    }.get(m, f"{m} ({bb})")


def _fmt_value(path: str, v) -> str:
    if path == "proxy.terms" and isinstance(v, list):
        return "terms " + "+".join(TERM_ABBR.get(t, t) for t in v)
    if path == "proxy.task":
        return f"proxy {v}"
    if isinstance(v, (list, dict)):
        v = json.dumps(v)
    return f"{path.split('.')[-1]}={v}"


def row_label(cfg: dict, paths: list[str]) -> str:
    extra = [_fmt_value(p, get_path(cfg, p, None)) for p in paths if p not in ("method", "backbone")]
    return base_label(cfg) + (f" [{', '.join(extra)}]" if extra else "")


def _row_sort_key(cfg: dict, first_seen: int):
    m, bb = cfg.get("method"), str(cfg.get("backbone"))
    return (METHOD_ORDER.index(m) if m in METHOD_ORDER else len(METHOD_ORDER),
            BACKBONE_ORDER.index(bb) if bb in BACKBONE_ORDER else len(BACKBONE_ORDER),
            first_seen)


# ---------------------------------------------------------------- tables


@dataclass
class Cell:
    values: list[float]
    seeds: list
    paper: tuple | None = None  # (mean, std|None, table, label)

    @property
    def mean(self) -> float:
        return statistics.fmean(self.values)

    @property
    def std(self) -> float:
        return statistics.pstdev(self.values) if len(self.values) > 1 else 0.0


@dataclass
class Row:
    label: str
    config: dict  # a representative config (seed 0's, or the first)
    cells: dict  # num_demos -> Cell
    bold: set = field(default_factory=set)  # columns (num_demos or "avg") in bold

    @property
    def avg(self) -> float | None:
        means = [c.mean for c in self.cells.values()]
        return statistics.fmean(means) if means else None


@dataclass
class Block:
    task: str
    columns: list  # demo counts, ascending
    rows: list[Row]


def _paper_value(cfg, task, n, paper: dict, tables: list[str] | None):
    all_tables = paper.get("tables") or {}
    for name in tables or list(all_tables):
        table = all_tables.get(name)
        if not table or not matches(cfg, table.get("setting") or {}):
            continue
        for prow in table.get("rows") or []:
            if not matches(cfg, prow.get("match") or {}):
                continue
            val = ((prow.get("results") or {}).get(task) or {}).get(n)
            if val is None:
                val = ((prow.get("results") or {}).get(task) or {}).get(str(n))
            if val is not None:
                mean, std = (list(val) + [None])[:2]
                return (mean, std, name, prow.get("label"))
    return None


def build_tables(results: list[dict], paper: dict | None = None, paper_tables: list[str] | None = None) -> list[Block]:
    paper = paper or {}
    paths = row_paths(results)
    by_task: dict[str, dict[str, list]] = defaultdict(lambda: defaultdict(list))
    first_seen: dict[str, int] = {}
    for r in results:
        cfg = r["config"]
        label = row_label(cfg, paths)
        first_seen.setdefault(label, len(first_seen))
        by_task[cfg["task"]][label].append(r)
    blocks = []
    for task in sorted(by_task, key=lambda t: list(TASK_NAMES).index(t) if t in TASK_NAMES else 99):
        rows, columns = [], set()
        for label, rs in by_task[task].items():
            cells: dict = {}
            for r in sorted(rs, key=lambda r: str(r["config"].get("seed"))):
                n = r["config"]["num_demos"]
                columns.add(n)
                cell = cells.setdefault(n, Cell(values=[], seeds=[]))
                cell.values.append(float(r["success_rate"]))
                cell.seeds.append(r["config"].get("seed"))
            rep = sorted(rs, key=lambda r: str(r["config"].get("seed")))[0]["config"]
            for n, cell in cells.items():
                cell.paper = _paper_value(rep, task, n, paper, paper_tables)
            rows.append(Row(label=label, config=rep, cells=dict(sorted(cells.items()))))
        rows.sort(key=lambda row: _row_sort_key(row.config, first_seen[row.label]))
        cols = sorted(columns)
        if len(rows) > 1:
            for col in [*cols, "avg"]:
                vals = [(row.avg if col == "avg" else row.cells[col].mean) for row in rows
                        if (col == "avg" and row.avg is not None) or col in row.cells]
                if len(vals) < 2:
                    continue
                best = max(vals)
                for row in rows:
                    v = row.avg if col == "avg" else (row.cells[col].mean if col in row.cells else None)
                    if v is not None and math.isclose(v, best, abs_tol=1e-9):
                        row.bold.add(col)
        blocks.append(Block(task=task, columns=cols, rows=rows))
    return blocks


def any_random_init(results: list[dict]) -> bool:
    for r in results:
        prov = r.get("provenance") or (r.get("metrics") or {}).get("provenance") or {}
        if not prov.get("pretrained", False):
            return True
    return False


def _ms(mean, std) -> str:
    return f"{mean:.2f} ({std:.2f})" if std is not None else f"{mean:.2f}"


def _cell_text(cell: Cell | None, n_expected: int) -> tuple[str, str]:
    """(ours, paper) texts of a cell."""
    if cell is None:
        return "–", ""
    ours = _ms(cell.mean, cell.std)
    if len(cell.values) != n_expected:
        ours += f" [n={len(cell.values)}]"
    paper = _ms(cell.paper[0], cell.paper[1]) if cell.paper else ""
    return ours, paper


def _expected_seeds(blocks) -> int:
    counts = Counter(len(c.values) for b in blocks for r in b.rows for c in r.cells.values())
    return counts.most_common(1)[0][0] if counts else 0


# ---------------------------------------------------------------- markdown


def _md_blocks(blocks, banner, n_seeds) -> list[str]:
    out = []
    for b in blocks:
        has_paper = any(c.paper for r in b.rows for c in r.cells.values())
        out.append(f"### {TASK_NAMES.get(b.task, b.task)} — success rate, mean (std) over {n_seeds} seed(s)")
        out.append("")
        if banner:
            out += [f"> **{RANDOM_BANNER}**", ""]
        head = ["Method", *[str(c) for c in b.columns], "Avg"]
        out.append("| " + " | ".join(head) + " |")
        out.append("|" + "---|" * len(head))
        for row in b.rows:
            cells = []
            for col in b.columns:
                ours, paper = _cell_text(row.cells.get(col), n_seeds)
                if col in row.bold:
                    ours = f"**{ours}**"
                cells.append(ours + (f" · paper {paper}" if paper else ""))
            avg = "–" if row.avg is None else f"{row.avg:.3f}"
            if "avg" in row.bold:
                avg = f"**{avg}**"
            out.append("| " + " | ".join([row.label, *cells, avg]) + " |")
        out.append("")
        if has_paper:
            out.append("`· paper` = the paper's number for the same method and setting (configs/paper_results.yaml).")
            out.append("")
    return out


def _param_rows(results):
    per: dict[str, list] = defaultdict(list)
    for r in results:
        pc = r.get("param_counts") or (r.get("metrics") or {}).get("param_counts")
        if pc:
            per[base_label(r["config"])].append(
                (r["config"], pc.get("encoder_trainable"), pc.get("trainable"), pc.get("total")))
    rows = []
    for label, items in per.items():
        counts = [sorted({item[i] for item in items if item[i] is not None}) for i in (1, 2, 3)]
        rows.append((items[0][0], label, *counts))
    rows.sort(key=lambda x: _row_sort_key(x[0], 0))
    return [row[1:] for row in rows]


def _fmt_count(vals) -> str:
    if not vals:
        return "–"
    f = lambda v: f"{v / 1e6:.2f}M" if v >= 1e5 else f"{v:,}"  # noqa: E731
    return f(vals[0]) if len(vals) == 1 else f"{f(vals[0])}–{f(vals[-1])}"


def _kp_metrics(results):
    """(columns, rows) with rows (task, label, N, {metric: Cell})."""
    paths = row_paths(results)
    groups: dict[tuple, dict[str, list]] = defaultdict(lambda: defaultdict(list))
    cols: list[str] = []
    for r in results:
        km = (r.get("metrics") or {}).get("keypoint_metrics")
        if not isinstance(km, dict):
            continue
        cfg = r["config"]
        key = (cfg["task"], row_label(cfg, paths), cfg["num_demos"])
        for name, v in _flat(km).items():
            if isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v):
                if name not in cols:
                    cols.append(name)
                groups[key][name].append(float(v))
    rows = [(t, label, n, {m: Cell(values=v, seeds=[]) for m, v in ms.items()})
            for (t, label, n), ms in sorted(groups.items(), key=lambda kv: (kv[0][0], kv[0][1], kv[0][2]))]
    return cols, rows


def render_markdown(res: Results, blocks, banner: bool, title: str) -> str:
    n_seeds = _expected_seeds(blocks)
    out = [f"# {title}", ""]
    out.append(f"{len(res.results)} finished run(s), {len(res.failed)} failed, {len(res.missing)} not run yet.")
    if res.stale:
        out.append(f"{len(res.stale)} result folder(s) from older versions of this grid were ignored.")
    out.append("")
    if banner:
        out += [f"> **{RANDOM_BANNER}**", ""]
    out += _md_blocks(blocks, banner, n_seeds)

    params = _param_rows(res.results)
    if params:
        out += ["## Trainable parameters", ""]
        if banner:
            out += [f"> **{RANDOM_BANNER}**", ""]
        out += ["| Method | trainable in the encoder (backbone + pooler) | trainable | total |", "|---|---|---|---|"]
        out += [f"| {label} | {_fmt_count(enc) if enc else '–'} | {_fmt_count(tr)} | {_fmt_count(to)} |"
                for label, enc, tr, to in params]
        out.append("")

    cols, kp = _kp_metrics(res.results)
    if kp:
        out += ["## Keypoint metrics, mean (std) over seeds", ""]
        if banner:
            out += [f"> **{RANDOM_BANNER}**", ""]
        out.append("| Task | Method | N | metric | mean (std) |")
        out.append("|---|---|---|---|---|")
        for t, label, n, cells in kp:
            out += [f"| {t} | {label} | {n} | {c} | {_ms(cells[c].mean, cells[c].std)} |" for c in cols if c in cells]
        out.append("")

    if res.failed:
        out += ["## Failed runs", ""]
        for err in res.failed:
            msg = str(err.get("error", "")).splitlines()[0][:200] if err.get("error") else ""
            out.append(f"- `{err.get('run_id')}` (attempts {err.get('attempts', 1)}): {msg}")
        out.append("")
    if res.missing:
        out += ["## Not run yet", ""] + [f"- `{m}`" for m in res.missing] + [""]
    return "\n".join(out)


# ---------------------------------------------------------------- csv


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


# ---------------------------------------------------------------- latex


def _tex(s: str) -> str:
    for a, b in [("\\", r"\textbackslash "), ("&", r"\&"), ("%", r"\%"), ("_", r"\_"), ("#", r"\#"),
                 ("—", "---"), ("–", "--"), ("·", r"$\cdot$")]:
        s = s.replace(a, b)
    return s


def render_latex(blocks, banner: bool) -> str:
    n_seeds = _expected_seeds(blocks)
    out = ["% generated by bench/report.py; needs \\usepackage{booktabs}"]
    for b in blocks:
        ncol = len(b.columns) + 2
        out += [r"\begin{table}[t]", r"\centering", r"\begin{tabular}{l" + "c" * (ncol - 1) + "}", r"\toprule"]
        if banner:
            out.append(rf"\multicolumn{{{ncol}}}{{l}}{{\textbf{{{_tex(RANDOM_BANNER)}}}}} \\")
            out.append(r"\midrule")
        out.append(rf"& \multicolumn{{{ncol - 1}}}{{c}}{{\textbf{{{_tex(TASK_NAMES.get(b.task, b.task))}}}}} \\")
        out.append(rf"\cmidrule(lr){{2-{ncol}}}")
        out.append(r"\textbf{Method} & " + " & ".join(rf"\textbf{{{c}}}" for c in b.columns) + r" & \textbf{Avg} \\")
        out.append(r"\midrule")
        for row in b.rows:
            cells = []
            for col in b.columns:
                cell = row.cells.get(col)
                if cell is None:
                    cells.append("--")
                    continue
                txt = f"{cell.mean:.2f} ({cell.std:.2f})"
                if col in row.bold:
                    txt = rf"\textbf{{{cell.mean:.2f}}} ({cell.std:.2f})"
                if cell.paper:
                    txt += rf" {{\scriptsize[{_ms(cell.paper[0], cell.paper[1])}]}}"
                cells.append(txt)
            avg = "--" if row.avg is None else f"{row.avg:.3f}"
            if "avg" in row.bold:
                avg = rf"\textbf{{{avg}}}"
            out.append(" & ".join([_tex(row.label), *cells, avg]) + r" \\")
        out += [r"\bottomrule", r"\end{tabular}"]
        cap = f"Success rate, {_tex(TASK_NAMES.get(b.task, b.task))}, mean (std) over {n_seeds} seed(s); best per column in bold."
        if any(c.paper for r in b.rows for c in r.cells.values()):
            cap += " The paper's value in brackets."
        if banner:
            cap += rf" \textbf{{{_tex(RANDOM_BANNER)}}}."
        out += [rf"\caption{{{cap}}}", r"\end{table}", ""]
    return "\n".join(out)


# ---------------------------------------------------------------- plots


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
    fig.tight_layout()
    try:
        atomic_write(path, lambda tmp: fig.savefig(tmp, format="png", dpi=120))
    finally:
        plt.close(fig)


# ---------------------------------------------------------------- entry point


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
    return {"files": [str(f) for f in files], "blocks": blocks, "random_init": banner,
            "results": len(res.results), "failed": len(res.failed), "missing": len(res.missing)}


__all__ += ["Results", "Block", "Row", "Cell", "row_paths", "row_label", "any_random_init", "_same"]

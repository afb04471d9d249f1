"""Rows, cells and blocks: a grid's results arranged in the paper's table layout.

Per task: one block, one row per method variant, one column per demo count plus Avg;
each cell is mean (std) over seeds (population std, ``ddof=0``) and keeps the
episodes' outcomes for the intervals; the best mean per column is bold.
"""

from __future__ import annotations

import json
import math
import statistics
from collections import Counter, defaultdict
from dataclasses import dataclass, field

from gap_rl.grid.episodes import evaluated_episodes
from gap_rl.grid.spec import canonical_json, dotted_paths, get_path, matches
from gap_rl.grid.stats import bootstrap_difference, wilson_interval
from gap_rl.methods import METHODS

RANDOM_BANNER = "backbone weights: RANDOM INIT — not comparable to the paper"

METHOD_ORDER = ["e2e", "avgpool", "ss", "afa", "policy_pretrain", "gap_frozen", "gap"]
BACKBONE_ORDER = ["resnet18", "resnet50", "efficientnet_lite0", "efficientnet_lite1", "efficientnet_lite2", "r3m", "r3m_18", "r3m_34", "r3m_50",
                  "dinov2", "dinov2_vits14", "dinov2_vitb14", "vc1", "vc1_vitb", "vc1_vitl"]
BACKBONE_NAMES = {"r3m": "R3M", "r3m_50": "R3M", "dinov2": "DINOv2", "dinov2_vits14": "DINOv2",
                  "vc1": "VC-1", "vc1_vitb": "VC-1", "vc1_vitl": "VC-1 ViT-L",
                  "resnet18": "ResNet-18", "resnet50": "ResNet-50", "efficientnet_lite0": "EfficientNet-Lite0",
                  "efficientnet_lite1": "EfficientNet-Lite1", "efficientnet_lite2": "EfficientNet-Lite2"}
TASK_NAMES = {"can": "Robomimic: Can", "square": "Robomimic: Square", "tool_hang": "Robomimic: Tool Hang",
              "stack_cube": "ManiSkill: StackCube", "lift": "Robomimic: Lift", "pick_cube": "ManiSkill: PickCube"}
# Paths that are columns, seeds or bookkeeping, never what tells two rows apart.
NOT_ROW_PATHS = {"task", "num_demos", "seed", "eval.seed", "data.total_demos"}
TERM_ABBR = {"center": "cen", "spread": "spr", "div": "div"}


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
        flat = dotted_paths(cfg)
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
        "gap_frozen": f"GAP, adapter frozen ({bb})",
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


def _tells_apart(cfg: dict, path: str) -> bool:
    """Whether ``path`` belongs in ``cfg``'s row label: not the method or backbone (the
    base label says them), and no ``proxy.*`` setting of a method that never reads it."""
    if path in ("method", "backbone"):
        return False
    method = METHODS.get(cfg.get("method"))
    return not (path.startswith("proxy.") and method is not None and not method.reads_proxy)


def _value_or_default(cfg: dict, path: str):
    """``path``'s value in a grid's config, or the run config's default where the grid leaves it
    out (a row of ``delta_min`` 0.05 beside one that never set it is 0.05 against 0.15, not None)."""
    try:
        return get_path(cfg, path)
    except KeyError:
        from gap_rl.config import RunConfig

        return get_path(RunConfig().to_dict(), path, None)


def row_label(cfg: dict, paths: list[str]) -> str:
    extra = [_fmt_value(p, _value_or_default(cfg, p)) for p in paths if _tells_apart(cfg, p)]
    return base_label(cfg) + (f" [{', '.join(extra)}]" if extra else "")


def _row_sort_key(cfg: dict, first_seen: int):
    m, bb = cfg.get("method"), str(cfg.get("backbone"))
    return (METHOD_ORDER.index(m) if m in METHOD_ORDER else len(METHOD_ORDER),
            BACKBONE_ORDER.index(bb) if bb in BACKBONE_ORDER else len(BACKBONE_ORDER),
            first_seen)


@dataclass
class Cell:
    values: list[float]
    seeds: list
    paper: tuple | None = None  # (mean, std|None, table, label)
    outcomes: list = field(default_factory=list)  # per seed: the episodes' successes (when recorded)
    episode_seeds: list = field(default_factory=list)  # per seed: the evaluation episodes' env seeds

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


def _episodes(r: dict) -> tuple[list[bool], list | None]:
    """The run's episode outcomes and env seeds: pooled with any added later when the
    results folder was loaded (``episodes_pooled``), else its grid evaluation's."""
    if "episodes_pooled" in r:
        return r["episodes_pooled"]["success"], r["episodes_pooled"]["seeds"]
    return evaluated_episodes(r)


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
                cell.seeds.append(r["config"].get("seed"))
                success, episode_seeds = _episodes(r)
                cell.values.append(sum(success) / len(success) if success else float(r["success_rate"]))
                if success:
                    cell.outcomes.append(success)
                    cell.episode_seeds.append(episode_seeds)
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
    return any(not _provenance(r).get("pretrained", False) for r in results)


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


def _provenance(r: dict) -> dict:
    return r.get("provenance") or (r.get("metrics") or {}).get("provenance") or {}


def backbone_description(r: dict) -> str:
    """What the run's image encoder was, as the tables state it: e.g. "ImageNet
    EfficientNet-Lite0, pretrained, frozen" or "ResNet-18, RANDOM INIT, frozen"."""
    cfg = r["config"]
    prov = _provenance(r)
    name = _bb(prov.get("backbone") or cfg.get("backbone"))
    training = "trained end to end" if cfg.get("method") == "e2e" else "frozen"
    if not prov.get("pretrained", False):
        return f"{name}, RANDOM INIT, {training}"
    dataset = str(prov.get("dataset") or "").split("-")[0]
    return f"{dataset + ' ' if dataset else ''}{name}, pretrained, {training}"


@dataclass
class IntervalRow:
    task: str
    num_demos: int
    label: str
    successes: int
    episodes: int
    seeds: int
    rate: float
    low: float
    high: float
    seed_std: float


def interval_rows(blocks: list[Block]) -> list[IntervalRow]:
    """Each cell's pooled success with its 95% Wilson interval (cells with recorded episodes)."""
    out = []
    for b in blocks:
        for col in b.columns:
            for row in b.rows:
                cell = row.cells.get(col)
                if cell is None or not cell.outcomes:
                    continue
                k, n = sum(map(sum, cell.outcomes)), sum(map(len, cell.outcomes))
                lo, hi = wilson_interval(k, n)
                out.append(IntervalRow(b.task, col, row.label, k, n, len(cell.outcomes), k / n, lo, hi, cell.std))
    return out


def _paired(cell: Cell, base: Cell) -> bool:
    """Both cells trained on the same seeds and evaluated every seed on the same episodes."""
    return (cell.seeds == base.seeds and len(cell.outcomes) == len(cell.seeds) == len(base.outcomes)
            and all(s is not None for s in cell.episode_seeds) and cell.episode_seeds == base.episode_seeds)


def comparisons(methods) -> list[tuple[str, str]]:
    """The ``(method, reference)`` pairs the report compares among ``methods``: each method
    against the from-scratch adapter (ss), then GAP, the method under study, against each
    other one (the paper's "+16% over AFA" kind of contrast)."""
    methods = {m for m in methods if m is not None}
    order = [m for m in METHOD_ORDER if m in methods] + sorted(methods - set(METHOD_ORDER))
    pairs = [(m, "ss") for m in order if m != "ss"] if "ss" in methods else []
    if "gap" in methods:
        pairs += [("gap", m) for m in order if m not in ("gap", "ss")]
    return pairs


def difference_rows(blocks: list[Block]) -> list[dict]:
    """Pooled success of a method minus that of its reference, per cell and pair of
    :func:`comparisons`, then each further row of a method (another proxy, loss or backbone)
    minus that method's first row, with a 95% two-level bootstrap interval (see
    :mod:`gap_rl.grid.stats`): paired when both share seeds and episodes, with the unpaired
    interval's half-width beside it. A method pair is skipped in a block where its reference
    is not exactly one row."""
    out = []
    for b in blocks:
        by_method: dict[str, list[Row]] = {}
        for row in b.rows:
            by_method.setdefault(row.config.get("method"), []).append(row)
        pairs = [(row, by_method[reference][0]) for method, reference in comparisons(by_method)
                 if len(by_method[reference]) == 1 for row in by_method[method]]
        pairs += [(row, rows[0]) for rows in by_method.values() for row in rows[1:]]
        for row, ref in pairs:
            for col in b.columns:
                cell, base = row.cells.get(col), ref.cells.get(col)
                if cell is None or base is None or not cell.outcomes or not base.outcomes:
                    continue
                diff = bootstrap_difference(cell.outcomes, base.outcomes, paired=_paired(cell, base))
                unpaired = diff if not diff["paired"] else bootstrap_difference(cell.outcomes, base.outcomes)
                out.append({"task": b.task, "num_demos": col, "label": row.label, "reference": ref.label, **diff,
                            "unpaired_half_width": (unpaired["high"] - unpaired["low"]) / 2})
    return out


def curve_rows(results: list[dict]) -> list[dict]:
    """Success against training steps, from runs that evaluated snapshots of themselves."""
    paths = row_paths(results)
    out = []
    for r in results:
        curve = (r.get("metrics") or {}).get("curve")
        if not curve:
            continue
        cfg = r["config"]
        for point in curve:
            lo, hi = wilson_interval(int(point["successes"]), int(point["episodes"]))
            out.append({"task": cfg["task"], "num_demos": cfg["num_demos"], "label": row_label(cfg, paths),
                        "seed": cfg.get("seed"), "step": int(point["step"]), "successes": int(point["successes"]),
                        "episodes": int(point["episodes"]), "rate": float(point["success_rate"]), "low": lo,
                        "high": hi, "batch_size": get_path(cfg, "train.batch_size", None)})
    return out


def stage_rows(results: list[dict]) -> list[dict]:
    """Stages reached per evaluated policy (``res["stages_reached"]``, see
    :func:`gap_rl.grid.stage_records.staged_evaluations`), with Wilson 95% intervals; the
    final policy's step is the run's last curve point (None without a curve)."""
    paths = row_paths(results)
    out = []
    for r in results:
        cfg = r["config"]
        curve = (r.get("metrics") or {}).get("curve") or []
        for ev in r.get("stages_reached") or []:
            step = ev["step"] if ev["step"] is not None else (int(curve[-1]["step"]) if curve else None)
            n = ev["episodes"]
            stages = [(name, ev["stage_counts"][name], *wilson_interval(ev["stage_counts"][name], n))
                      for name in ev["stage_names"]]
            out.append({"task": cfg["task"], "num_demos": cfg["num_demos"], "label": row_label(cfg, paths),
                        "method": cfg.get("method"), "seed": cfg.get("seed"), "step": step,
                        "final": ev["step"] is None, "episodes": n, "stages": stages,
                        "episode_stages": ev["episode_stages"], "episode_seeds": ev["seeds"]})
    return out


def pooled_stage_rows(results: list[dict]) -> list[dict]:
    """:func:`stage_rows` summed over training seeds, per task, demo count, method row and
    training steps, with Wilson 95% intervals on the pooled episodes; only points that
    several seeds evaluated (one seed's row is already in :func:`stage_rows`)."""
    groups: dict[tuple, list[dict]] = defaultdict(list)
    for r in stage_rows(results):
        groups[(r["task"], r["num_demos"], r["label"], r["step"], r["final"])].append(r)
    out = []
    for (task, n, label, step, final), rows in groups.items():
        if len(rows) < 2:
            continue
        names = [name for name, *_ in rows[0]["stages"]]
        if any([name for name, *_ in r["stages"]] != names for r in rows):
            raise ValueError(f"{task}, {label}: the seeds' evaluations record different stages "
                             f"({sorted({tuple(name for name, *_ in r['stages']) for r in rows})}); "
                             "expected the same stage names for every seed")
        episodes = sum(r["episodes"] for r in rows)
        counts = [sum(r["stages"][k][1] for r in rows) for k in range(len(names))]
        out.append({"task": task, "num_demos": n, "label": label, "step": step, "final": final,
                    "seeds": sorted((r["seed"] for r in rows), key=str), "episodes": episodes,
                    "stages": [(name, c, *wilson_interval(c, episodes)) for name, c in zip(names, counts)]})
    return out


def stage_difference_rows(results: list[dict]) -> list[dict]:
    """Per stage, the share of episodes that reached it for a method minus its reference
    (the pairs of :func:`comparisons`), per task, demo count and training steps, with a
    95% two-level bootstrap interval (paired when both share training seeds and episodes).
    A pair is skipped where either method has several rows (variants) or no such point."""
    groups: dict[tuple, dict[str, list[dict]]] = defaultdict(lambda: defaultdict(list))
    for r in stage_rows(results):
        groups[(r["task"], r["num_demos"], r["step"])][r["method"]].append(r)
    out = []
    for (task, n, step), by_method in sorted(groups.items(), key=lambda kv: (kv[0][0], kv[0][1], kv[0][2] or 0)):
        for method, reference in comparisons(by_method):
            a, b = by_method[method], by_method[reference]
            if len({r["label"] for r in a}) != 1 or len({r["label"] for r in b}) != 1:
                continue
            a, b = sorted(a, key=lambda r: str(r["seed"])), sorted(b, key=lambda r: str(r["seed"]))
            paired = ([r["seed"] for r in a] == [r["seed"] for r in b]
                      and all(x["episode_seeds"] == y["episode_seeds"] for x, y in zip(a, b)))
            for k, (name, *_) in enumerate(a[0]["stages"]):
                flags = [[[bool(e[k]) for e in r["episode_stages"]] for r in rows] for rows in (a, b)]
                diff = bootstrap_difference(*flags, paired=paired)
                out.append({"task": task, "num_demos": n, "step": step, "label": a[0]["label"],
                            "reference": b[0]["label"], "stage": name, **diff})
    return out

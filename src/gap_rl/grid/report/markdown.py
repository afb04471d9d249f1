"""The report as Markdown."""

from __future__ import annotations

import math
from collections import defaultdict

from gap_rl.grid.report.loading import Results
from gap_rl.grid.spec import dotted_paths
from gap_rl.grid.report.tables import (
    RANDOM_BANNER, TASK_NAMES, Cell, _cell_text, _expected_seeds, _ms, _row_sort_key, backbone_description,
    base_label, curve_rows, difference_rows, interval_rows, pooled_stage_rows, row_label, row_paths,
    stage_difference_rows, stage_rows,
)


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


def _demo_digests(results) -> tuple[int, list]:
    """Runs that recorded their training demos, and per demo file and count with more than one
    content digest among its runs: ``(file, num_demos, [(digest, parts, seeds)])``. Files are
    collected per host, so a grid resumed elsewhere can train on demos that differ in their bits."""
    per: dict[tuple, dict[str, dict]] = defaultdict(dict)
    recorded = 0
    for r in results:
        demos = (r.get("metrics") or {}).get("demos") or {}
        if not demos.get("content_sha256"):
            continue
        recorded += 1
        entry = per[(demos["file"], demos.get("num_demos"))].setdefault(
            demos["content_sha256"], {"parts": {}, "seeds": set()})
        entry["seeds"].add(r["config"].get("seed"))
        for part in ("actions_sha256", "images_sha256"):
            if demos.get(part):
                entry["parts"][part] = demos[part]
    differing = [(file, n, [(d, e["parts"], sorted(e["seeds"], key=str)) for d, e in sorted(digests.items())])
                 for (file, n), digests in sorted(per.items(), key=lambda kv: str(kv[0])) if len(digests) > 1]
    return recorded, differing


def _md_demo_digests(results) -> list[str]:
    recorded, differing = _demo_digests(results)
    if not recorded:
        return []
    if not differing:
        return ["Training demos: every run of a demo file and count trained on the same demos "
                f"(one content digest each; {recorded} run(s) recorded it).", ""]
    out = ["## Training demos that differ between runs", "",
           "Runs of the same demo file and count whose demos differ in content (the file was collected "
           "again, e.g. on another host). Where both runs recorded the digest's parts, they say whether "
           "the actions (physics), the frames (renderer) or both differ.", "",
           "| Demo file | demos | content digest | actions | frames | seeds |", "|---|---|---|---|---|---|"]
    for file, n, digests in differing:
        for digest, parts, seeds in digests:
            actions, frames = (parts.get(k, "")[:12] or "not recorded" for k in ("actions_sha256", "images_sha256"))
            out.append(f"| {file} | {n} | {digest[:12]} | {actions} | {frames} | {', '.join(map(str, seeds))} |")
    out.append("")
    return out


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
        for name, v in dotted_paths(km).items():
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
        out.append(f"{len(res.stale)} result folder(s) outside this grid's run list (`grid.json`: another version of the grid, or copied in) were ignored.")
    added = [r for r in res.results if (r.get("episodes_pooled") or {}).get("added_files")]
    if added:
        totals = sorted({len(r["episodes_pooled"]["seeds"]) for r in added})
        out.append(f"{len(added)} run(s) were evaluated on more held-out episodes after the grid's evaluation "
                   f"(`bench/more_episodes.py`; {' or '.join(map(str, totals))} episodes each in all); "
                   "every rate and interval below pools them.")
    out.append("")
    encoders = sorted({backbone_description(r) for r in res.results})
    if encoders:
        out += [f"Image encoder: {'; '.join(encoders)}.", ""]
    if banner:
        out += [f"> **{RANDOM_BANNER}**", ""]
    out += _md_blocks(blocks, banner, n_seeds)
    out += _md_intervals(blocks, banner)
    out += _md_curve(res.results, banner)
    out += _md_stages(res.results, banner)
    out += _md_demo_digests(res.results)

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


def _md_intervals(blocks, banner) -> list[str]:
    rows = interval_rows(blocks)
    if not rows:
        return []
    out = ["## Success with 95% intervals", ""]
    if banner:
        out += [f"> **{RANDOM_BANNER}**", ""]
    out += ["Pooled over seeds and episodes; interval: Wilson score on the pooled episodes; "
            "std: population std of the per-seed rates.", "",
            "| Task | N | Method | successes / episodes | seeds | success | 95% interval | std over seeds |",
            "|---|---|---|---|---|---|---|---|"]
    out += [f"| {r.task} | {r.num_demos} | {r.label} | {r.successes}/{r.episodes} | {r.seeds} | {r.rate:.3f} | "
            f"[{r.low:.3f}, {r.high:.3f}] | {r.seed_std:.3f} |" for r in rows]
    out.append("")
    diffs = difference_rows(blocks)
    if diffs:
        methods = sorted({d["method"] for d in diffs})
        out += ["### Differences between methods", "",
                "Each method against the from-scratch adapter (ss), then GAP against each other method, then "
                "each further row of a method against that method's first row. "
                + "; ".join(methods) + f" ({diffs[0]['draws']:,} draws, 95% percentile interval). The last column "
                "is the half-width of the unpaired two-level bootstrap (each method resampled on its own).", "",
                "| Task | N | Method − reference | difference | 95% interval | half-width | paired | "
                "unpaired half-width |", "|---|---|---|---|---|---|---|---|"]
        out += [f"| {d['task']} | {d['num_demos']} | {d['label']} − {d['reference']} | {d['difference']:+.3f} | "
                f"[{d['low']:+.3f}, {d['high']:+.3f}] | ±{(d['high'] - d['low']) / 2:.3f} | "
                f"{'yes' if d['paired'] else 'no'} | ±{d['unpaired_half_width']:.3f} |" for d in diffs]
        out.append("")
    return out


def _md_curve(results, banner) -> list[str]:
    rows = curve_rows(results)
    if not rows:
        return []
    out = ["## Success against training steps", ""]
    if banner:
        out += [f"> **{RANDOM_BANNER}**", ""]
    out += ["EMA snapshots of each run evaluated on the same episodes as its final policy; the last step is the "
            "final checkpoint. Interval: Wilson 95%.", "",
            "| Task | N | Method | seed | training steps | samples seen | successes / episodes | success | 95% interval |",
            "|---|---|---|---|---|---|---|---|---|"]
    for r in sorted(rows, key=lambda r: (r["task"], r["num_demos"], r["label"], str(r["seed"]), r["step"])):
        seen = f"{r['step'] * r['batch_size']:,}" if r["batch_size"] else "–"
        out.append(f"| {r['task']} | {r['num_demos']} | {r['label']} | {r['seed']} | {r['step']:,} | {seen} | "
                   f"{r['successes']}/{r['episodes']} | {r['rate']:.3f} | [{r['low']:.3f}, {r['high']:.3f}] |")
    out.append("")
    return out


def _md_stage_tables(rows: list[dict], seeds_header: str, seeds_text) -> list[str]:
    """One table per task of :func:`stage_rows`-shaped rows; ``seeds_text(row)`` fills the
    seeds column."""
    out = []
    for task in sorted({r["task"] for r in rows}):
        task_rows = sorted((r for r in rows if r["task"] == task),
                           key=lambda r: (r["num_demos"], r["label"], seeds_text(r), r["step"] or 0, r["final"]))
        names = [name for name, *_ in task_rows[0]["stages"]]
        out += [f"| Task | N | Method | {seeds_header} | training steps | episodes | "
                + " | ".join(f"`{n}`" for n in names) + " |",
                "|---|---|---|---|---|---|" + "---|" * len(names)]
        for r in task_rows:
            step = "–" if r["step"] is None else f"{r['step']:,}"
            cells = " | ".join(f"{k}/{r['episodes']} [{lo:.2f}, {hi:.2f}]" for _, k, lo, hi in r["stages"])
            out.append(f"| {task} | {r['num_demos']} | {r['label']} | {seeds_text(r)} | {step} | {r['episodes']} "
                       f"| {cells} |")
        out.append("")
    return out


def _md_stages(results, banner) -> list[str]:
    rows = stage_rows(results)
    if not rows:
        return []
    out = ["## Stages reached", ""]
    if banner:
        out += [f"> **{RANDOM_BANNER}**", ""]
    out += ["Episodes that reached each of the task's stages on the way to success (`gap_rl.envs.stages`), "
            "on the same episodes as the success rates; interval: Wilson 95%.", ""]
    out += _md_stage_tables(rows, "seed", lambda r: str(r["seed"]))
    pooled = pooled_stage_rows(results)
    if pooled:
        out += ["### Stages reached, pooled over seeds", "",
                "The rows above summed over the training seeds that evaluated the same point; "
                "interval: Wilson 95% on the pooled episodes.", ""]
        out += _md_stage_tables(pooled, "seeds", lambda r: ", ".join(str(s) for s in r["seeds"]))
    diffs = stage_difference_rows(results)
    if diffs:
        out += ["### Differences in stages reached", "",
                "Share of episodes that reached the stage, method − reference (the pairs of the success "
                f"differences), {diffs[0]['draws']:,} bootstrap draws, 95% percentile interval.", "",
                "| Task | N | training steps | Method − reference | stage | difference | 95% interval | paired |",
                "|---|---|---|---|---|---|---|---|"]
        out += [f"| {d['task']} | {d['num_demos']} | {'–' if d['step'] is None else format(d['step'], ',')} | "
                f"{d['label']} − {d['reference']} | `{d['stage']}` | {d['difference']:+.3f} | "
                f"[{d['low']:+.3f}, {d['high']:+.3f}] | {'yes' if d['paired'] else 'no'} |" for d in diffs]
        out.append("")
    return out

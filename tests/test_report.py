"""bench/report.py on constructed results: layout, bold, banner, paper numbers, files."""

from __future__ import annotations

import csv
import io
import json
import statistics
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from gap_rl.atomic import atomic_write_json
from gap_rl.grid.report import RANDOM_BANNER, build_tables, load_paper_results, make_report
from gap_rl.grid.spec import config_hash, run_id

REPO = Path(__file__).resolve().parents[1]

PAPER_LIKE = {
    "weights": "pretrained",
    "adapter": {"num_keypoints": 16},
    "train": {"epochs": 1000, "batch_size": 512},
    "proxy": {"task": "lift", "num_demos": 100, "steps": 10000, "terms": ["center", "spread", "div"]},
    "data": {"total_demos": 50},
    "eval": {"episodes": 50, "seed": 100000},
}


def make_cfg(task, method, backbone, n, seed, **over):
    cfg = json.loads(json.dumps(PAPER_LIKE))
    cfg.update(task=task, method=method, backbone=backbone, num_demos=n, seed=seed)
    for k, v in over.items():
        if isinstance(v, dict):
            cfg.setdefault(k, {}).update(v)
        else:
            cfg[k] = v
    return cfg


def write_result(root: Path, cfg: dict, sr: float, pretrained=True, kp=None, params=(100, 1000)):
    rid = run_id(cfg)
    metrics = {"success_rate": sr, "successes": int(sr * 50), "episodes": 50,
               "param_counts": {"trainable": params[0], "total": params[1]},
               "provenance": {"pretrained": pretrained}, "timings": {}}
    if kp is not None:
        metrics["keypoint_metrics"] = kp
    atomic_write_json(root / rid / "result.json", {
        "status": "ok", "run_id": rid, "config": cfg, "config_hash": config_hash(cfg), "metrics": metrics,
        "success_rate": sr, "provenance": metrics["provenance"], "param_counts": metrics["param_counts"]})
    return rid


def results_of(root: Path):
    return [json.loads(p.read_text()) for p in sorted(root.glob("*/result.json"))]


@pytest.fixture
def table_one(tmp_path):
    """Can, 2 rows x 2 demo counts x 3 seeds with known means; GAP matches the paper setting."""
    root = tmp_path / "grid"
    vals = {("ss", "vc1"): {15: [0.4, 0.5, 0.6], 30: [0.8, 0.8, 0.8]},
            ("gap", "vc1"): {15: [0.6, 0.7, 0.8], 30: [0.7, 0.8, 0.9]}}
    for (m, bb), per_n in vals.items():
        for n, srs in per_n.items():
            for seed, sr in enumerate(srs):
                write_result(root, make_cfg("can", m, bb, n, seed), sr)
    return root


def test_table_layout_bold_and_avg(table_one):
    blocks = build_tables(results_of(table_one), load_paper_results())
    (block,) = blocks
    assert block.task == "can" and block.columns == [15, 30]
    assert [r.label for r in block.rows] == ["VC-1 + SS", "GAP (VC-1)"]
    ss, gap = block.rows
    assert ss.cells[15].mean == pytest.approx(0.5) and ss.cells[15].std == pytest.approx(statistics.pstdev([.4, .5, .6]))
    assert gap.cells[15].mean == pytest.approx(0.7)
    assert ss.avg == pytest.approx(0.65) and gap.avg == pytest.approx(0.75)
    assert gap.bold == {15, 30, "avg"} and ss.bold == {30}  # 0.8 vs 0.8 tie: both bold
    # paper numbers (Table I, Can) beside ours: both rows match the paper's setting
    assert gap.cells[15].paper[:2] == (0.62, 0.06) and gap.cells[30].paper[:2] == (0.94, 0.04)
    assert ss.cells[30].paper[:2] == (0.82, 0.05)


def test_report_files_no_banner_when_pretrained(table_one):
    rep = make_report(table_one)
    out = table_one / "report"
    md = (out / "report.md").read_text()
    assert not rep["random_init"] and RANDOM_BANNER not in md
    assert "| GAP (VC-1) | **0.70 (0.08)** · paper 0.62 (0.06) | **0.80 (0.08)** · paper 0.94 (0.04) | **0.750** |" in md
    assert "| VC-1 + SS | 0.50 (0.08) · paper 0.49 (0.06) | **0.80 (0.00)** · paper 0.82 (0.05) | 0.650 |" in md
    rows = list(csv.DictReader(io.StringIO((out / "report.csv").read_text())))
    gap15 = next(r for r in rows if r["row"] == "GAP (VC-1)" and r["num_demos"] == "15")
    assert gap15["mean"] == "0.7000" and gap15["best"] == "1" and gap15["paper_mean"] == "0.62"
    assert gap15["n_seeds"] == "3" and gap15["seeds"] == "0 1 2" and gap15["paper_table"] == "main"
    tex = (out / "report.tex").read_text()
    assert r"\textbf{0.70} (0.08)" in tex and r"\textbf{Avg}" in tex and "RANDOM" not in tex
    png = out / "plots" / "success_can.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "## Trainable parameters" in md


def test_banner_on_every_table_and_no_paper_when_setting_differs(tmp_path):
    root = tmp_path / "g"
    for seed in (0, 1):
        write_result(root, make_cfg("can", "gap", "resnet18", 15, seed, weights=None), 0.1 * seed,
                     pretrained=False, kp={"agentview": {"on_mask": 0.5 + seed / 10}})
        write_result(root, make_cfg("square", "ss", "resnet18", 15, seed, weights=None), 0.2, pretrained=False)
    rep = make_report(root)
    assert rep["random_init"]
    md = (root / "report" / "report.md").read_text()
    # one banner at the top, one per task table, one on params, one on keypoint metrics
    assert md.count(RANDOM_BANNER) == 1 + 2 + 1 + 1
    assert "· paper" not in md  # weights differ from the paper's setting: no paper numbers
    assert "| can | GAP (ResNet-18) | 15 | agentview.on_mask | 0.55 (0.05) |" in md
    csv_text = (root / "report" / "report.csv").read_text()
    assert csv_text.startswith(f"# {RANDOM_BANNER}")
    tex = (root / "report" / "report.tex").read_text()
    assert tex.count("RANDOM INIT") >= 2 * 2  # banner row + caption per table
    assert sorted(p.name for p in (root / "report" / "plots").iterdir()) == ["success_can.png", "success_square.png"]


def test_ablation_rows_are_told_apart_and_matched(tmp_path):
    root = tmp_path / "loss"
    subsets = [["center", "spread", "div"], ["center", "div"], ["div"]]
    ids = [write_result(root, make_cfg("square", "gap", "vc1", 30, seed, proxy={"terms": terms}), 0.3)
           for terms in subsets for seed in range(3)]
    atomic_write_json(root / "grid.json", {"name": "loss_ablation", "report": {"paper": ["loss"]},
                                            "runs": ids + ["missing-run"]})
    rep = make_report(root)
    (block,) = rep["blocks"]
    labels = [r.label for r in block.rows]
    assert labels == ["GAP (VC-1) [terms cen+spr+div]", "GAP (VC-1) [terms cen+div]", "GAP (VC-1) [terms div]"]
    assert [r.cells[30].paper[:2] for r in block.rows] == [(0.37, None), (0.24, None), (0.22, None)]
    assert all(r.cells[30].paper[2] == "loss" for r in block.rows)
    assert rep["missing"] == 1
    assert "- `missing-run`" in (root / "report" / "report.md").read_text()


def test_row_labels_give_proxy_settings_only_to_methods_that_read_them(tmp_path):
    """GAP arms on two proxies beside an SS run: SS's (unused) proxy is not in its label."""
    root = tmp_path / "proxies"
    write_result(root, make_cfg("can", "ss", "vc1", 30, 0), 0.3)
    for task in ("lift", "stack_cube"):
        write_result(root, make_cfg("can", "gap", "vc1", 30, 0, proxy={"task": task}), 0.4)
    write_result(root, make_cfg("can", "gap_frozen", "vc1", 30, 0, proxy={"task": "lift"}), 0.2)
    (block,) = build_tables(results_of(root))
    assert sorted(r.label for r in block.rows) == [
        "GAP (VC-1) [proxy lift]", "GAP (VC-1) [proxy stack_cube]",
        "GAP, adapter frozen (VC-1) [proxy lift]", "VC-1 + SS"]


def test_a_row_that_leaves_a_setting_out_is_labelled_with_its_default(tmp_path):
    from gap_rl.config import ProxyConfig

    root = tmp_path / "dmin"
    write_result(root, make_cfg("can", "gap", "vc1", 30, 0), 0.4)
    write_result(root, make_cfg("can", "gap", "vc1", 30, 0, proxy={"delta_min": 0.05}), 0.3)
    (block,) = build_tables(results_of(root))
    assert sorted(r.label for r in block.rows) == [
        "GAP (VC-1) [delta_min=0.05]", f"GAP (VC-1) [delta_min={ProxyConfig().delta_min}]"]


def test_failed_and_stale_runs_are_listed(tmp_path):
    root = tmp_path / "g"
    good = write_result(root, make_cfg("can", "gap", "vc1", 15, 0), 0.5)
    old = write_result(root, make_cfg("can", "gap", "vc1", 15, 0, train={"lr": 1}), 0.9)
    atomic_write_json(root / "bad-run" / "error.json", {"run_id": "bad-run", "error": "ValueError: boom\nmore",
                                                       "attempts": 2})
    atomic_write_json(root / "grid.json", {"name": "g", "runs": [good, "bad-run"]})
    rep = make_report(root)
    md = (root / "report" / "report.md").read_text()
    assert rep["results"] == 1 and rep["failed"] == 1
    assert "- `bad-run` (attempts 2): ValueError: boom" in md
    assert "1 result folder(s) outside this grid's run list" in md
    assert old not in md


def test_report_cli(table_one, tmp_path):
    out = subprocess.run([sys.executable, str(REPO / "bench" / "report.py"), str(table_one), "--out",
                          str(tmp_path / "rep"), "--no-plots"], capture_output=True, text=True, cwd=REPO)
    assert out.returncode == 0, out.stderr
    assert (tmp_path / "rep" / "report.md").exists() and not (tmp_path / "rep" / "plots").exists()


def test_paper_results_transcription_is_consistent():
    paper = yaml.safe_load((REPO / "configs" / "paper_results.yaml").read_text())
    main = paper["tables"]["main"]["rows"]
    tasks = ["can", "square", "tool_hang", "stack_cube"]
    per_task_rows = {t: [r for r in main if t in r["results"]] for t in tasks}
    for t in tasks:
        assert len(per_task_rows[t]) == 6  # E-E, 3 x SS, AFA, GAP
        for row in per_task_rows[t]:
            vals = row["results"][t]
            assert sorted(vals) == [15, 20, 30, 50]
            # the paper's Avg column is the mean of the four means (to its rounding)
            assert statistics.fmean(v[0] for v in vals.values()) == pytest.approx(row["avg"][t], abs=0.0051)
    # GAP is best on average on every task (Table I); E-E is best on StackCube at 15 demos
    for t in tasks:
        best = max(per_task_rows[t], key=lambda r: r["avg"][t])
        assert best["match"]["method"] == "gap"
    sc15 = max(per_task_rows["stack_cube"], key=lambda r: r["results"]["stack_cube"][15][0])
    assert sc15["match"]["method"] == "e2e"
    assert len(paper["tables"]["loss"]["rows"]) == 7


def _with_episodes(root: Path, method: str, seed: int, successes, episode_seeds, **over):
    cfg = make_cfg("can", method, "vc1", 30, seed, **over)
    rid = write_result(root, cfg, sum(successes) / len(successes))
    path = root / rid / "result.json"
    record = json.loads(path.read_text())
    record["metrics"]["evaluation"] = {"episode_success": [bool(x) for x in successes], "seeds": list(episode_seeds)}
    atomic_write_json(path, record)


def test_comparisons_put_each_method_against_ss_then_gap_against_the_others():
    from gap_rl.grid.report.tables import comparisons

    assert comparisons({"gap", "ss", "afa", "e2e"}) == [
        ("e2e", "ss"), ("afa", "ss"), ("gap", "ss"), ("gap", "e2e"), ("gap", "afa")]
    assert comparisons({"gap", "afa"}) == [("gap", "afa")]  # no ss: GAP's own contrasts only
    assert comparisons({"ss", "afa"}) == [("afa", "ss")]


def test_report_gives_gap_against_afa_beside_both_against_ss(tmp_path):
    from gap_rl.grid.report.tables import difference_rows

    rng = np.random.default_rng(1)
    for seed in range(3):
        _with_episodes(tmp_path, "ss", seed, rng.random(30) < 0.5, range(100, 130))
        _with_episodes(tmp_path, "afa", seed, rng.random(30) < 0.1, range(100, 130))
        _with_episodes(tmp_path, "gap", seed, rng.random(30) < 0.9, range(100, 130))
    diffs = {(d["label"], d["reference"]): d["difference"] for d in difference_rows(build_tables(results_of(tmp_path)))}
    assert set(diffs) == {("AFA (VC-1)", "VC-1 + SS"), ("GAP (VC-1)", "VC-1 + SS"), ("GAP (VC-1)", "AFA (VC-1)")}
    assert diffs["GAP (VC-1)", "AFA (VC-1)"] == pytest.approx(
        diffs["GAP (VC-1)", "VC-1 + SS"] - diffs["AFA (VC-1)", "VC-1 + SS"])
    assert diffs["GAP (VC-1)", "AFA (VC-1)"] > 0.5
    make_report(tmp_path)
    assert "| GAP (VC-1) − AFA (VC-1) |" in (tmp_path / "report" / "report.md").read_text()


def test_a_further_row_of_a_method_is_compared_with_that_methods_first_row(tmp_path):
    from gap_rl.grid.report.tables import difference_rows

    rng = np.random.default_rng(2)
    for seed in range(3):
        _with_episodes(tmp_path, "ss", seed, rng.random(30) < 0.1, range(100, 130))
        _with_episodes(tmp_path, "gap", seed, rng.random(30) < 0.8, range(100, 130), proxy={"task": "lift"})
        _with_episodes(tmp_path, "gap", seed, rng.random(30) < 0.3, range(100, 130), proxy={"task": "place_sphere"})
    blocks = build_tables(results_of(tmp_path))
    diffs = {(d["label"], d["reference"]): d for d in difference_rows(blocks)}
    first, further = [r.label for r in blocks[0].rows if r.config["method"] == "gap"]
    assert {first, further} == {"GAP (VC-1) [proxy lift]", "GAP (VC-1) [proxy place_sphere]"}
    assert set(diffs) == {(first, "VC-1 + SS"), (further, "VC-1 + SS"), (further, first)}
    assert diffs[further, first]["paired"]
    assert diffs[further, first]["difference"] == pytest.approx(
        diffs[further, "VC-1 + SS"]["difference"] - diffs[first, "VC-1 + SS"]["difference"])
    lift_minus_sphere = diffs[further, first]["difference"] * (1 if "lift" in further else -1)
    assert lift_minus_sphere > 0.3


@pytest.mark.parametrize("same_episodes", [True, False])
def test_difference_is_paired_only_when_seeds_and_episodes_match(tmp_path, same_episodes):
    from gap_rl.grid.report.tables import difference_rows

    rng = np.random.default_rng(0)
    for seed in range(3):
        hard = rng.random(30) < 0.4
        _with_episodes(tmp_path, "ss", seed, ~hard & (rng.random(30) < 0.8), range(100, 130))
        _with_episodes(tmp_path, "gap", seed, ~hard, range(100, 130) if same_episodes else range(200, 230))
    (diff,) = difference_rows(build_tables(results_of(tmp_path)))
    assert diff["label"] == "GAP (VC-1)" and diff["reference"] == "VC-1 + SS" and diff["difference"] > 0
    assert diff["paired"] is same_episodes
    half = (diff["high"] - diff["low"]) / 2
    if same_episodes:
        assert half < diff["unpaired_half_width"]
    else:
        assert half == pytest.approx(diff["unpaired_half_width"])
    make_report(tmp_path)
    md = (tmp_path / "report" / "report.md").read_text()
    assert ("| GAP (VC-1) − VC-1 + SS |" in md) and (("| yes |" in md) is same_episodes)


def test_report_lists_runs_whose_training_demos_differ(tmp_path):
    root = tmp_path / "grid"

    def with_demos(cfg, digest, actions=None, images=None):
        rid = write_result(root, cfg, 0.5)
        path = root / rid / "result.json"
        result = json.loads(path.read_text())
        result["metrics"]["demos"] = {"file": "square-demos-x.hdf5", "num_demos": 30, "content_sha256": digest,
                                      **({"actions_sha256": actions, "images_sha256": images} if actions else {})}
        atomic_write_json(path, result)

    for seed in (0, 1):
        for m in ("gap", "ss"):
            with_demos(make_cfg("square", m, "vc1", 30, seed), "a" * 64)
    make_report(root, plots=False)
    report = (root / "report" / "report.md").read_text()
    assert "trained on the same demos (one content digest each; 4 run(s)" in report
    assert "differ between runs" not in report
    with_demos(make_cfg("square", "gap", "vc1", 30, 2), "b" * 64, actions="c" * 64, images="d" * 64)
    make_report(root, plots=False)
    report = (root / "report" / "report.md").read_text()
    assert "## Training demos that differ between runs" in report
    assert "| square-demos-x.hdf5 | 30 | aaaaaaaaaaaa | not recorded | not recorded | 0, 1 |" in report
    assert "| square-demos-x.hdf5 | 30 | bbbbbbbbbbbb | cccccccccccc | dddddddddddd | 2 |" in report

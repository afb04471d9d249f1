"""Where each stage of a results folder ran and how fast: runs, demo collection, GAP pretraining.

  python bench/stage_timings.py RESULTS_ROOT        # prints, and writes RESULTS_ROOT/stage_timings.json
  python bench/stage_timings.py RESULTS_ROOT --shared-dir DIR   # artefacts not under RESULTS_ROOT/_shared

``bench/gpu_check.sh`` ends with it. Per run (``<grid>/<run>/result.json``): device, backbone
and whether its weights were pretrained, feature / training / evaluation seconds, training
steps/s, evaluation env steps/s, success with its 95% Wilson interval. Per shared artefact:
a demo file's demos and env steps, a GAP adapter's pretraining steps/s, and each one's
build time where a grid log under RESULTS_ROOT (``*.log``: the grid's own
"artefact built: KEY (Ns)" lines) has it.
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))

from gap_rl.atomic import atomic_write_json  # noqa: E402
from gap_rl.grid.stats import wilson_interval  # noqa: E402

_BUILT = re.compile(r"artefact built: (\S+) \(([0-9.]+)s\)")
_RUN_TIMINGS = ("artifacts_s", "features_s", "train_s", "eval_s", "wall_s")


def build_seconds(root: Path) -> dict[str, float]:
    """Artefact key -> seconds its build took, from the grid logs under ``root``. A grid that
    finds an artefact already built logs it too, in a fraction of a second: the longest wins."""
    out: dict[str, float] = {}
    for log in sorted(root.glob("*.log")):
        for key, sec in _BUILT.findall(log.read_text(errors="replace")):
            out[key] = max(float(sec), out.get(key, 0.0))
    return out


def run_row(result: dict, grid: str) -> dict:
    m, t, dev = result["metrics"], result["timings"], result.get("device") or {}
    ev, tr = m.get("evaluation", {}), m.get("training", {})
    lo, hi = wilson_interval(m["successes"], m["episodes"])
    return {
        "grid": grid, "device": dev.get("device"), "gpu": dev.get("gpu"),
        "backbone_autocast": dev.get("backbone_autocast"),
        "backbone": result["config"]["backbone"], "weights": result["config"]["weights"],
        **{k: t.get(k) for k in _RUN_TIMINGS},
        "train_steps": tr.get("steps"), "train_steps_per_second": tr.get("steps_per_second"),
        "eval_device": ev.get("device"), "eval_num_envs": ev.get("num_envs"),
        "eval_env_steps_per_second": ev.get("env_steps_per_second"),
        "successes": m["successes"], "episodes": m["episodes"], "success_95ci": [lo, hi],
    }


def demo_row(path: Path, seconds: float | None) -> dict:
    from gap_rl.data.hdf5_reader import dataset_info

    info = dataset_info(path)  # complete demos only
    steps, demos = info["total"], len(info["demos"])
    return {"kind": "demos", "demos": demos, "env_steps": steps, "build_s": seconds,
            "env_steps_per_second": steps / seconds if seconds else None}


def adapter_row(meta: dict, seconds: float | None) -> dict:
    fit = meta.get("pretraining", {}).get("fit", {})
    return {"kind": "gap_adapter", "build_s": seconds, "pretrain_steps": fit.get("steps"),
            "pretrain_s": fit.get("seconds"), "pretrain_steps_per_second": fit.get("steps_per_second")}


def stage_timings(root: Path, shared: Path | None = None) -> dict:
    """Rows for every run under ``root`` and every artefact under ``shared``
    (default ``root/_shared``, as ``bench/run.py`` lays it out)."""
    shared = root / "_shared" if shared is None else shared
    built = build_seconds(root)
    runs = {}
    for path in sorted(root.glob("*/*/result.json")):
        if path.parents[1].name.startswith("_"):
            continue
        res = json.loads(path.read_text())
        runs[res["run_id"]] = run_row(res, path.parents[1].name)
    artifacts = {}
    for path in sorted((shared / "demos").glob("*.hdf5")):  # <task>-demos-<hash>.hdf5, key demos-<hash>
        seconds = next((sec for key, sec in built.items() if path.stem.endswith("-" + key)), None)
        artifacts[path.stem] = demo_row(path, seconds)
    for path in sorted(shared.glob("*_adapter/*/adapter/adapter.json")):
        key = path.parents[1].name
        artifacts[key] = adapter_row(json.loads(path.read_text()), built.get(key))
    return {"results": str(root), "runs": runs, "artifacts": artifacts}


def _fmt(x, spec: str) -> str:
    return "-" if x is None else format(x, spec)


def print_timings(t: dict) -> None:
    print(f"stage timings under {t['results']}")
    for run_id, r in t["runs"].items():
        lo, hi = r["success_95ci"]
        print(f"\n{run_id} ({r['grid']}): {r['device']} ({r['gpu']}), backbone {r['backbone']} "
              f"(weights {r['weights'] or 'random'}), autocast {r['backbone_autocast']}; "
              f"evaluation on {r['eval_device']} with {r['eval_num_envs']} env(s)")
        for key in _RUN_TIMINGS:
            print(f"  {key:12s} {_fmt(r[key], '9.1f')} s")
        print(f"  training     {_fmt(r['train_steps_per_second'], '9.1f')} steps/s ({r['train_steps']} steps)")
        print(f"  evaluation   {_fmt(r['eval_env_steps_per_second'], '9.1f')} env steps/s; "
              f"success {r['successes']}/{r['episodes']} [{lo:.2f}, {hi:.2f}]")
    for key, a in t["artifacts"].items():
        if a["kind"] == "demos":
            print(f"\n{key}: {a['demos']} demos, {a['env_steps']} env steps, built in {_fmt(a['build_s'], '.1f')} s "
                  f"({_fmt(a['env_steps_per_second'], '.1f')} env steps/s)")
        else:
            print(f"\n{key}: pretraining {a['pretrain_steps']} steps in {_fmt(a['pretrain_s'], '.1f')} s "
                  f"({_fmt(a['pretrain_steps_per_second'], '.1f')} steps/s); artefact (features + pretraining) "
                  f"{_fmt(a['build_s'], '.1f')} s")


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("results", type=Path, help="a --results-root of bench/run.py")
    p.add_argument("--shared-dir", type=Path, default=None, help="its shared artefacts (default RESULTS/_shared)")
    args = p.parse_args(argv)
    if not args.results.is_dir():
        p.error(f"no results folder {args.results}")
    t = stage_timings(args.results, args.shared_dir)
    print_timings(t)
    atomic_write_json(args.results / "stage_timings.json", t)
    print(f"\nwritten: {args.results / 'stage_timings.json'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

#!/usr/bin/env bash
# The one GPU check (issue 13): run it once on a machine with CUDA.
#
#   bench/gpu_check.sh                  # everything below on cuda
#   bench/gpu_check.sh --dry-run        # what it would run (works on a CPU-only machine)
#   bench/gpu_check.sh --device cuda:1 --results /tmp/gpu_check --num-envs 4
#
# 1. tests/test_devices.py and tests/test_batched_eval.py (fast ones): with CUDA present the
#    stage tests also run with device="cuda", which catches a module or batch left on the host.
# 2. bench/run.py --grid smoke --device <device> into a fresh results folder (collection of a
#    few demos, feature caches, GAP pretraining, policy training, evaluation).
# 3. One smoke policy evaluated again with --num-envs N (default 2) episodes side by side:
#    the per-episode successes must equal the grid's serial evaluation.
# 4. Where each stage ran and how long it took (from result.json and adapter.json).
# Exit status: non-zero when a step fails. Everything is written under --results.
set -euo pipefail

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
PYTHON="${PYTHON:-python}"
DEVICE=cuda
RESULTS=""
DRY_RUN=0
NUM_ENVS=2

while [[ $# -gt 0 ]]; do
  case "$1" in
    --device) DEVICE="$2"; shift 2 ;;
    --results) RESULTS="$2"; shift 2 ;;
    --num-envs) NUM_ENVS="$2"; shift 2 ;;
    --dry-run) DRY_RUN=1; shift ;;
    -h|--help) sed -n '2,15p' "$0"; exit 0 ;;
    *) echo "gpu_check.sh: unknown argument '$1' (see --help)" >&2; exit 2 ;;
  esac
done
RESULTS="${RESULTS:-$ROOT/results/gpu_check-$(date +%Y%m%d-%H%M%S)}"
cd "$ROOT"
export PYTHONPATH="$ROOT/src${PYTHONPATH:+:$PYTHONPATH}"
GRID_ARGS=(--grid smoke --device "$DEVICE" --results-root "$RESULTS")

step() {  # step NAME COMMAND...: run and time it; set -e stops the script when it fails
  local name="$1"; shift
  echo "== $name: $*"
  local t0; t0=$(date +%s.%N)
  "$@"
  echo "== $name: $(awk -v a="$t0" -v b="$(date +%s.%N)" 'BEGIN { printf "%.1f", b - a }') s"
}

if [[ "$DRY_RUN" == 1 ]]; then
  echo "gpu_check (dry run): device $DEVICE, results $RESULTS"
  echo "would run: $PYTHON -m pytest -q tests/test_devices.py tests/test_batched_eval.py -m 'not slow'"
  echo "would run: $PYTHON bench/run.py ${GRID_ARGS[*]} --no-progress --no-report"
  echo "would run: $PYTHON -m gap_rl.evaluate ... --num-envs $NUM_ENVS --device $DEVICE (against the first run's eval.json)"
  exec "$PYTHON" bench/run.py "${GRID_ARGS[@]}" --dry-run
fi

check_device() {
  "$PYTHON" -c "
import torch
from gap_rl.devices import device_record, resolve_device
print(device_record(resolve_device('$DEVICE')), 'torch', torch.__version__, 'CUDA', torch.version.cuda)"
}

batched_eval() {  # the first smoke run's policy with NUM_ENVS envs, against its serial eval.json
  "$PYTHON" - "$RESULTS" "$NUM_ENVS" "$DEVICE" <<'EOF'
import json
import subprocess
import sys
from pathlib import Path

root, num_envs, device = Path(sys.argv[1]), sys.argv[2], sys.argv[3]
run = sorted(p.parent for p in root.glob("smoke/*/eval.json"))[0]
from gap_rl.experiment import with_defaults

cfg = with_defaults(json.loads((run / "config.json").read_text())["config"])
serial = json.loads((run / "eval.json").read_text())
out = run / f"eval_num_envs_{num_envs}.json"
cmd = [sys.executable, "-m", "gap_rl.evaluate", "--policy", str(run / "policy"), "--task", cfg["task"],
       "--episodes", str(serial["episodes"]), "--seed", str(serial["seeds"][0]),
       "--image-size", str(cfg["data"]["image_size"]), "--inference-steps", str(cfg["eval"]["num_inference_steps"]),
       "--execute", str(cfg["policy"]["execute"]), "--num-envs", num_envs, "--device", device, "--out", str(out)]
if cfg["eval"]["max_episode_steps"] is not None:
    cmd += ["--max-episode-steps", str(cfg["eval"]["max_episode_steps"])]
subprocess.run(cmd, check=True)
batched = json.loads(out.read_text())
print(f"{run.name}: serial {serial['episode_success']} ({serial['env_steps_per_second']:.1f} env steps/s); "
      f"{num_envs} envs {batched['episode_success']} ({batched['env_steps_per_second']:.1f} env steps/s)")
sys.exit(0 if batched["episode_success"] == serial["episode_success"] else 1)
EOF
}

summary() {
  "$PYTHON" - "$RESULTS" <<'EOF'
import json
import sys
from pathlib import Path

root = Path(sys.argv[1])
print(f"stage timings under {root}")
for path in sorted(root.glob("smoke/*/result.json")):
    res = json.loads(path.read_text())
    m, t, dev = res["metrics"], res["timings"], res.get("device") or {}
    ev = m.get("evaluation", {})
    print(f"\n{res['run_id']}: {dev.get('device')} ({dev.get('gpu')}), backbone autocast {dev.get('backbone_autocast')}; "
          f"evaluation on {ev.get('device')} with {ev.get('num_envs')} env(s)")
    for key in ("artifacts_s", "features_s", "train_s", "eval_s", "wall_s"):
        if t.get(key) is not None:
            print(f"  {key:12s} {t[key]:9.1f} s")
    print(f"  training     {m['training'].get('steps_per_second') or 0:9.1f} steps/s")
    print(f"  evaluation   {ev.get('env_steps_per_second') or 0:9.1f} env steps/s, success rate {m['success_rate']}")
for path in sorted((root / "_shared").glob("*_adapter/*/adapter/adapter.json")):
    fit = json.loads(path.read_text()).get("pretraining", {}).get("fit", {})
    print(f"\n{path.parents[1].name}: pretraining {fit.get('seconds') or 0:.1f} s, "
          f"{fit.get('steps_per_second') or 0:.1f} steps/s")
EOF
}

step "device" check_device
step "device tests" "$PYTHON" -m pytest -q tests/test_devices.py tests/test_batched_eval.py -m "not slow"
step "smoke grid" "$PYTHON" bench/run.py "${GRID_ARGS[@]}" --no-progress --no-report
step "batched evaluation" batched_eval
summary
echo "gpu_check: done; results in $RESULTS"

#!/usr/bin/env bash
# The one GPU check (issue 13): run it once on a machine with CUDA. On the lent machine,
# which lacks the simulators and TorchRL, bench/device_run.sh unpacks them and calls this.
#
#   bench/gpu_check.sh                  # everything below on cuda
#   bench/gpu_check.sh --dry-run        # what it would run (works on a CPU-only machine)
#   bench/gpu_check.sh --device cuda:1 --results /tmp/gpu_check --num-envs 4 --cell-timeout 300
#
# 0. The device PyTorch sees.
# 1. tests/test_devices.py and tests/test_batched_eval.py (fast ones): with CUDA present the
#    stage tests also run with device="cuda", which catches a module or batch left on the host.
# 2. bench/run.py --grid smoke --device <device> into a fresh results folder (collection of a
#    few demos, feature caches, GAP pretraining, policy training, evaluation).
# 3. One smoke policy evaluated again with --num-envs N (default 2) episodes side by side:
#    the per-episode successes must equal the grid's serial evaluation.
# 4. One Table I cell, --cell GRID (default gpu_cell: Can, GAP, 15 demos, seed 0, paper
#    settings, EfficientNet-Lite0), with --workers W (default 4), for at most --cell-timeout
#    seconds (default 0: no limit) or until --deadline (Unix time, less 40 s for step 5);
#    --no-cell skips it. It starts first and runs in the background beside steps 1-3 (the
#    lent machine's time is short); a cell cut off leaves the timings of what it finished.
# 5. bench/stage_timings.py: where each stage ran and its throughput (stage_timings.json).
# Exit status: non-zero when a step fails or the cell is cut off. Everything is under --results.
set -euo pipefail

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
PYTHON="${PYTHON:-python}"
DEVICE=cuda
RESULTS=""
DRY_RUN=0
NUM_ENVS=2
CELL=gpu_cell
CELL_TIMEOUT=0
DEADLINE=0
WORKERS=4

while [[ $# -gt 0 ]]; do
  case "$1" in
    --device) DEVICE="$2"; shift 2 ;;
    --results) RESULTS="$2"; shift 2 ;;
    --num-envs) NUM_ENVS="$2"; shift 2 ;;
    --cell) CELL="$2"; shift 2 ;;
    --no-cell) CELL=""; shift ;;
    --cell-timeout) CELL_TIMEOUT="$2"; shift 2 ;;
    --deadline) DEADLINE="$2"; shift 2 ;;
    --workers) WORKERS="$2"; shift 2 ;;
    --dry-run) DRY_RUN=1; shift ;;
    -h|--help) sed -n '2,23p' "$0"; exit 0 ;;
    *) echo "gpu_check.sh: unknown argument '$1' (see --help)" >&2; exit 2 ;;
  esac
done
RESULTS="${RESULTS:-$ROOT/results/gpu_check-$(date +%Y%m%d-%H%M%S)}"
cd "$ROOT"
export PYTHONPATH="$ROOT/src${PYTHONPATH:+:$PYTHONPATH}"
GRID_ARGS=(--grid smoke --device "$DEVICE" --results-root "$RESULTS")
CELL_ARGS=(--grid "$CELL" --device "$DEVICE" --workers "$WORKERS" --results-root "$RESULTS")

step() {  # step NAME COMMAND...: run and time it; returns its status (set -e then stops the script)
  local name="$1"; shift
  echo "== $name: $*"
  local t0 rc=0; t0=$(date +%s.%N)
  "$@" || rc=$?
  echo "== $name: $(awk -v a="$t0" -v b="$(date +%s.%N)" 'BEGIN { printf "%.1f", b - a }') s"
  return "$rc"
}

if [[ "$DRY_RUN" == 1 ]]; then
  echo "gpu_check (dry run): device $DEVICE, results $RESULTS"
  echo "would run: $PYTHON -m pytest -q tests/test_devices.py tests/test_batched_eval.py -m 'not slow'"
  echo "would run: $PYTHON bench/run.py ${GRID_ARGS[*]} --no-progress --no-report"
  echo "would run: $PYTHON -m gap_rl.evaluate ... --num-envs $NUM_ENVS --device $DEVICE (against the first run's eval.json)"
  "$PYTHON" bench/run.py "${GRID_ARGS[@]}" --dry-run
  if [[ -n "$CELL" ]]; then
    echo "would run, beside the above: $PYTHON bench/run.py ${CELL_ARGS[*]} --no-progress --no-report" \
      "(at most $CELL_TIMEOUT s; 0: no limit)"
    "$PYTHON" bench/run.py "${CELL_ARGS[@]}" --dry-run
  fi
  exit 0
fi
mkdir -p "$RESULTS"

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

logged() {  # logged FILE COMMAND...: run, its output also into FILE (stage_timings reads the grids' logs)
  local log="$1"; shift
  "$@" 2>&1 | tee "$log"
}

step "device" check_device
CELL_RC=0
CELL_PID=""
if [[ -n "$CELL" ]]; then  # in the background, beside steps 1-3: the cell needs most of the time
  LEFT=1
  if [[ "$DEADLINE" != 0 ]]; then
    LEFT=$((DEADLINE - $(date +%s) - 40))
    if [[ "$CELL_TIMEOUT" == 0 ]] || (( LEFT < CELL_TIMEOUT )); then CELL_TIMEOUT=$LEFT; fi
  fi
  if (( LEFT < 1 )); then  # (a timeout of 0 would mean no limit)
    echo "== table I cell: skipped, the deadline has passed"
    CELL_RC=124
  else
    echo "== table I cell, in the background (log $RESULTS/cell.log, at most $CELL_TIMEOUT s; 0: no limit):" \
      "$PYTHON bench/run.py ${CELL_ARGS[*]} --no-progress --no-report"
    CELL_T0=$(date +%s.%N)
    timeout --kill-after=30 "$CELL_TIMEOUT" "$PYTHON" bench/run.py "${CELL_ARGS[@]}" --no-progress --no-report \
      > "$RESULTS/cell.log" 2>&1 &
    CELL_PID=$!
    trap '[[ -n "$CELL_PID" ]] && kill "$CELL_PID" 2> /dev/null' EXIT  # a failed step stops the cell too
  fi
fi
step "device tests" "$PYTHON" -m pytest -q tests/test_devices.py tests/test_batched_eval.py -m "not slow"
step "smoke grid" logged "$RESULTS/smoke.log" "$PYTHON" bench/run.py "${GRID_ARGS[@]}" --no-progress --no-report
step "batched evaluation" batched_eval
if [[ -n "$CELL_PID" ]]; then
  wait "$CELL_PID" || CELL_RC=$?
  CELL_PID=""
  tail -n 5 "$RESULTS/cell.log"
  echo "== table I cell: $(awk -v a="$CELL_T0" -v b="$(date +%s.%N)" 'BEGIN { printf "%.1f", b - a }') s," \
    "exit status $CELL_RC (124: cut off)"
fi
step "stage timings" "$PYTHON" bench/stage_timings.py "$RESULTS"
echo "gpu_check: done; results in $RESULTS"
exit "$CELL_RC"

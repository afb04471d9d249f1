"""Measure env throughput and scripted-expert success (numbers for docs/envs.md).

  python bench/env_speed.py speed --tasks lift stack_cube --steps 200
  python bench/env_speed.py success --tasks lift can --seeds 20 --image-size 32

`speed`: env.step() calls/s with both cameras at --image-size, with and without
masks, stepping the scripted expert's actions (expert planning time excluded).
`success`: scripted-expert success over seeds 0..N-1 (images do not influence the
experts, so a small --image-size only saves rendering time). Success is the env's own
check. Tasks with stages (``gap_rl.envs.stages``; e.g. tool_hang: frame grasped /
upright / inserted, tool grasped / hung) also get a table of how many episodes reached each one.
"""

import argparse
import json
import time

import torch
from torchrl.envs.utils import step_mdp

from gap_rl.envs import make_env
from gap_rl.envs.experts import make_expert, run_episode


def speed(task, image_size, masks, steps):
    env = make_env(task, image_size=image_size, masks=masks)
    expert = make_expert(task, env)
    n, t_step, t_reset, resets, seed = 0, 0.0, 0.0, 0, 0
    while n < steps:
        env.set_seed(seed)
        seed += 1
        t0 = time.perf_counter()
        td = env.reset()
        t_reset += time.perf_counter() - t0
        resets += 1
        expert.reset(td)
        while n < steps:
            td["action"] = expert.act(td)
            t0 = time.perf_counter()
            td = env.step(td)
            t_step += time.perf_counter() - t0
            n += 1
            if td["next", "done"].item():
                break
            td = step_mdp(td)
    env.close()
    return dict(task=task, image_size=image_size, masks=masks, steps=n,
                steps_per_s=round(n / t_step, 2), reset_s=round(t_reset / resets, 3))


def phase_table(task, reached, wins):
    """Markdown table: episodes that reached each of the task's stages, then env success."""
    n = len(wins)
    lines = [f"phases reached ({task}, {n} seeds):", "| phase | episodes | seeds that missed it |", "|---|---|---|"]
    for name in reached[0] if reached else ():
        missed = [s for s, r in enumerate(reached) if not r[name]]
        lines.append(f"| {name} | {n - len(missed)}/{n} | {missed if missed else '-'} |")
    missed = [s for s, w in enumerate(wins) if not w]
    lines.append(f"| success (env check) | {n - len(missed)}/{n} | {missed if missed else '-'} |")
    return "\n".join(lines)


def success(task, seeds, image_size):
    env = make_env(task, image_size=image_size, masks=False)
    expert = make_expert(task, env)
    wins, lengths, reached, t0 = [], [], [], time.perf_counter()
    for s in range(seeds):
        traj, ok = run_episode(env, expert, seed=s)
        wins.append(bool(ok))
        lengths.append(int(traj.shape[0]))
        line = dict(task=task, seed=s, success=ok, steps=lengths[-1])
        if env.stage_names:
            reached.append(env.stages_reached)
            line["reached"] = [k for k, v in reached[-1].items() if v]
        print(json.dumps(line), flush=True)
    env.close()
    ok_len = [n for n, w in zip(lengths, wins) if w]
    if reached:
        print(phase_table(task, reached, wins), flush=True)
    out = dict(task=task, seeds=seeds, successes=sum(wins),
               mean_steps_success=round(sum(ok_len) / max(len(ok_len), 1), 1),
               failed_seeds=[s for s, w in enumerate(wins) if not w],
               wall_s=round(time.perf_counter() - t0, 1))
    if reached:
        out["phases"] = {k: sum(r[k] for r in reached) for k in reached[0]}
    return out


def main():
    p = argparse.ArgumentParser()
    p.add_argument("mode", choices=["speed", "success"])
    p.add_argument("--tasks", nargs="+", default=["lift", "stack_cube"])
    p.add_argument("--steps", type=int, default=200)
    p.add_argument("--seeds", type=int, default=20)
    p.add_argument("--image-size", type=int, default=84)
    a = p.parse_args()
    torch.set_num_threads(1)
    for task in a.tasks:
        if a.mode == "speed":
            for masks in (False, True):
                print("RESULT", json.dumps(speed(task, a.image_size, masks, a.steps)), flush=True)
        else:
            print("RESULT", json.dumps(success(task, a.seeds, a.image_size)), flush=True)


if __name__ == "__main__":
    main()

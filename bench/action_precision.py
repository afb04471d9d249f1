"""How precise must a policy's actions be on a task, and how precise is a trained one?

Two measurements on a task's scripted demos (an HDF5 demo file of ``gap_rl.collect``):

* ``teacher-forced``: a trained policy (``--policy``) replans every ``--execute`` steps of a
  demo while the env is driven by the demo's own actions, so every observation window is
  one the policy was trained on; it prints the mean absolute difference between the
  executed part of each chunk and the demo's actions, per action dimension. With
  ``--teacher-first K`` past the policy's own demos (or a file of other demos) the
  windows are ones it never saw: its error on new scenes before any compounding.
* ``noisy-replay``: the demos' actions replayed open loop with Gaussian noise added to
  the arm dimensions (not the gripper), either fresh at every step (``iid``) or held for
  each ``--execute``-step chunk (``chunk``: what one wrong chunk does), with standard
  deviation ``scale * sqrt(pi/2) * error`` per dimension, ``error`` being the
  teacher-forced error (the Gaussian whose mean absolute value it is). Success rate per
  noise setting.

Together they say whether a policy whose closed-loop success is zero makes errors that
matter at that task's precision. Example (StackCube, docs/results/stack_cube/)::

    python bench/action_precision.py --task stack_cube --demos results/_shared/demos/stack_cube-demos-80bfd717825c.hdf5 \\
        --policy results/stack_cube_curve/stack_cube-ss-efficientnet_lite0-n30-s0-bdc4efae/policy \\
        --out docs/results/stack_cube/action_precision.json
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np
import torch

from gap_rl.numerics import CpuIsaError, pin_cpu_isa


def _read_demos(demo_file: Path, count: int) -> list[tuple[int, np.ndarray]]:
    """``(env seed, actions)`` of the file's first ``count`` demos, read once."""
    import h5py

    from gap_rl.data.hdf5_reader import list_demos

    names = list_demos(demo_file)
    if count > len(names):
        raise ValueError(f"{demo_file}: asked for {count} demos, the file has {len(names)}")
    with h5py.File(demo_file, "r") as f:
        out = []
        for name in names[:count]:
            demo = f["data"][name]
            if "seed" not in demo.attrs:
                raise KeyError(f"{demo_file}: demo {name!r} has no 'seed' attribute (collected by gap_rl.collect?)")
            out.append((int(demo.attrs["seed"]), demo["actions"][:].astype(np.float32)))
    return out


def _env_steps(env, td, actions):
    """Step ``env`` through ``actions`` from ``td``; (td after the last step, success)."""
    from torchrl.envs.utils import step_mdp

    for a in actions:
        td = env.step(td.set("action", torch.as_tensor(a)))
        if td["next", "success"].item():
            return step_mdp(td), True
        if td["next", "done"].item():
            return step_mdp(td), False
        td = step_mdp(td)
    return td, False


def teacher_forced_error(task: str, policy_dir: Path, demos: list[tuple[int, np.ndarray]], execute: int,
                         image_size: int | None) -> dict:
    from gap_rl.envs import make_env
    from gap_rl.loops.evaluate import policy_env
    from gap_rl.policy.actor import DiffusionChunkActor
    from gap_rl.policy.io import frozen_backbone, image_size_for, load_policy

    policy, meta = load_policy(policy_dir)
    image_size = image_size_for(meta, image_size)
    backbone = frozen_backbone(meta)
    actor = DiffusionChunkActor(policy, num_inference_steps=10, seed=0)
    errors = []
    for seed, actions in demos:
        env = policy_env(make_env(task, image_size=image_size, seed=seed), policy, backbone)
        try:
            td = env.reset()
            for t in range(0, len(actions) - execute + 1, execute):
                actor.reset_noise([t])
                chunk = actor.sample(td.unsqueeze(0))[0, :execute].numpy()
                errors.append(np.abs(chunk - actions[t:t + execute]).mean(0))
                td, _ = _env_steps(env, td, actions[t:t + execute])
        finally:
            env.close()
    return {"demo_seeds": [seed for seed, _ in demos], "replans": len(errors), "image_size": image_size,
            "backbone_provenance": backbone.provenance if backbone is not None else meta["backbone"],
            "mean_abs_error": [round(float(e), 5) for e in np.mean(errors, 0)]}


def noisy_replay(task: str, demos: list[tuple[int, np.ndarray]], error: np.ndarray, settings, execute: int,
                 seed: int) -> list[dict]:
    from gap_rl.envs import make_env

    env = make_env(task, image_size=32, seed=0)  # the frames are not looked at
    arm = slice(0, len(error))
    rng = np.random.default_rng(seed)
    out = []
    try:
        for mode, scale in settings:
            sigma = scale * math.sqrt(math.pi / 2) * error
            wins = 0
            for demo_seed, actions in demos:
                # past the demo's end, hold still (a plan that ended just short)
                hold = env.backend.hold_action(actions[-1])
                actions = np.concatenate([actions, np.repeat(hold[None], 2 * execute, 0)])
                noisy = actions.copy()
                for t in range(len(actions)):
                    if mode == "iid" or t % execute == 0:
                        noise = rng.normal(0.0, sigma)
                    noisy[t, arm] += noise
                env.backend.seed(demo_seed)
                _, success = _env_steps(env, env.reset(), np.clip(noisy, -1, 1))
                wins += success
            out.append({"noise": mode, "scale": scale, "successes": wins, "episodes": len(demos)})
            print(f"  noise {mode} x{scale}: {wins}/{len(demos)}", flush=True)
    finally:
        env.close()
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--task", required=True)
    p.add_argument("--demos", required=True, type=Path, help="HDF5 demo file of the task")
    p.add_argument("--policy", type=Path, help="trained policy folder (for the teacher-forced error)")
    p.add_argument("--error", type=float, nargs="+", help="arm-dimension errors to use instead of --policy's")
    p.add_argument("--teacher-demos", type=int, default=2, help="demos for the teacher-forced error")
    p.add_argument("--teacher-first", type=int, default=0,
                   help="index of the first of them in the file (past the policy's own demos: held-out windows)")
    p.add_argument("--replay-demos", type=int, default=12,
                   help="demos replayed per noise setting (first N; 0: no replay)")
    p.add_argument("--scales", type=float, nargs="+", default=[1, 2, 4], help="noise scales for the chunk noise")
    p.add_argument("--execute", type=int, default=8, help="actions run per chunk")
    p.add_argument("--image-size", type=int, default=None,
                   help="frames for the teacher-forced error (default: the size the policy trained at)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", type=Path, help="write the result JSON here")
    args = p.parse_args(argv)
    try:
        pin_cpu_isa()  # before PyTorch's first operation: the teacher-forced error runs the policy
    except CpuIsaError as err:
        p.error(str(err))
    if args.policy is None and args.error is None:
        p.error("give --policy (to measure the error) or --error")
    if not args.demos.is_file():
        p.error(f"--demos: no file {args.demos}")

    start = time.perf_counter()
    if min(args.teacher_demos, args.teacher_first, args.replay_demos) < 0:
        p.error("--teacher-demos, --teacher-first and --replay-demos must be >= 0")
    teacher = slice(args.teacher_first, args.teacher_first + args.teacher_demos)
    demos = _read_demos(args.demos, max(args.replay_demos, teacher.stop if args.policy else 0))
    result = {"task": args.task, "demos_file": str(args.demos), "execute": args.execute, "seed": args.seed}
    if args.policy is not None:
        print(f"teacher-forced error of {args.policy} on demos {teacher.start}..{teacher.stop - 1}", flush=True)
        tf = teacher_forced_error(args.task, args.policy, demos[teacher], args.execute, args.image_size)
        print(f"  mean |chunk - demo| per action dim: {tf['mean_abs_error']}", flush=True)
        result.update(policy=str(args.policy), teacher_forced=tf)
    from gap_rl.envs import TASKS

    arm_dims = TASKS[args.task].action_dim - 1  # the last dimension is the gripper
    error = np.asarray(args.error if args.error is not None else result["teacher_forced"]["mean_abs_error"][:arm_dims])
    if error.shape != (arm_dims,):
        p.error(f"--error: expected {arm_dims} arm-dimension values for {args.task}, got {error.size}")
    settings = [("none", 0.0), ("iid", 1.0)] + [("chunk", float(s)) for s in args.scales]
    result["arm_error"] = error.tolist()
    result["noisy_replay"] = []
    if args.replay_demos:
        print(f"noisy replay of demos 0..{args.replay_demos - 1}", flush=True)
        result["noisy_replay"] = noisy_replay(args.task, demos[:args.replay_demos], error, settings, args.execute,
                                              args.seed)
    result["seconds"] = round(time.perf_counter() - start, 1)
    if args.out:
        from gap_rl.atomic import atomic_write_json

        atomic_write_json(args.out, result)
    print(json.dumps({k: result[k] for k in ("noisy_replay", "seconds")}))
    return 0


if __name__ == "__main__":
    sys.exit(main())

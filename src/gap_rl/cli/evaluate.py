"""Roll a trained policy out in its task: success rate over seeded episodes.

    gap-evaluate --policy runs/can_gap/policy --task can --episodes 20 \\
        --out runs/can_gap/eval.json [--videos runs/can_gap/videos --num-videos 3]

Episodes use seeds ``seed, seed + 1, ...`` so two policies meet the same initial
states; each episode's diffusion noise is seeded with its episode seed too, so
``--num-envs N`` (N episodes side by side, one batched policy call) runs the same
episodes. Success is success-once (any step); for a task with stages the record also
says which ones each episode reached (``episode_stages``, ``stage_counts``), and
``command`` how it was made (the arguments, package versions, git state and host). Videos
show both cameras side by side.

(``python -m gap_rl.evaluate`` is the same command.)
"""

from __future__ import annotations

import argparse
import functools
import json
import sys
from pathlib import Path

from gap_rl.cli._common import add_device_arg, command_record, reports_user_errors
from gap_rl.config import DataConfig, EvalConfig, PolicyConfig
from gap_rl.numerics import pin_cpu_isa

# the run config's defaults are this command's defaults
EVAL, DATA, POLICY = EvalConfig(), DataConfig(), PolicyConfig()


@reports_user_errors("gap-evaluate")
def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="gap-evaluate", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--policy", required=True, help="policy folder written by gap_rl.train")
    p.add_argument("--task", required=True)
    p.add_argument("--episodes", type=int, default=EVAL.episodes)
    p.add_argument("--seed", type=int, default=EVAL.seed, help="episode i runs with seed + i")
    p.add_argument("--image-size", type=int, default=None,
                   help=f"frame size (default: the one the policy trained at, else {DATA.image_size})")
    p.add_argument("--max-episode-steps", type=int, default=EVAL.max_episode_steps)
    p.add_argument("--inference-steps", type=int, default=EVAL.num_inference_steps, help="DDIM steps per action chunk")
    p.add_argument("--execute", type=int, default=POLICY.execute, help="actions run per chunk before replanning")
    p.add_argument("--weights", default="meta", help="backbone weights: 'meta' (as recorded), 'pretrained', a path")
    p.add_argument("--num-envs", type=int, default=EVAL.num_envs,
                   help="episodes run side by side in a TorchRL SerialEnv (default 1: one env, episode after episode)")
    p.add_argument("--parallel-envs", action="store_true",
                   help="with --num-envs > 1: one worker process per env (TorchRL ParallelEnv)")
    p.add_argument("--render-every-frame", action="store_true",
                   help="render the cameras at every step (default: only the frames the policy reads when it "
                        "replans, the same episodes; videos always render every frame)")
    add_device_arg(p)
    p.add_argument("--out", help="write the result JSON here")
    p.add_argument("--videos", help="folder for episode videos (MP4)")
    p.add_argument("--num-videos", type=int, default=2)
    p.add_argument("--parent-pid", type=int, default=None,
                   help="end when this process, the one that started the evaluation, ends (Linux; the grid "
                        "passes it so that a killed grid leaves no evaluation running)")
    args = p.parse_args(argv)
    if args.parent_pid is not None:
        from gap_rl.parent_death import end_with_parent

        end_with_parent(args.parent_pid)
    pin_cpu_isa()  # a bad GAP_RL_CPU_ISA is the user's error; the pin itself came with gap_rl.cli

    from gap_rl.atomic import atomic_write_json
    from gap_rl.envs import get_task, make_env
    from gap_rl.loops.evaluate import evaluate_policy
    from gap_rl.policy.io import frozen_backbone, image_size_for, load_policy

    if args.num_envs < 1:
        p.error(f"--num-envs must be >= 1, got {args.num_envs}")
    get_task(args.task)  # an unknown name stops here, before the policy loads
    policy, meta = load_policy(args.policy)
    backbone = frozen_backbone(meta, args.weights)
    on_rollout = None
    if args.videos:
        import torch

        from gap_rl.viz.media import save_video

        def on_rollout(i, rollout, success):
            if i >= args.num_videos:
                return
            frames = []
            for t in range(rollout.batch_size[0]):
                views = [rollout[t][cam, "pixels"] for cam in meta["cameras"] if (cam, "pixels") in rollout.keys(True)]
                views = [v[-1] if v.dim() == 4 else v for v in views]  # e2e keeps a frame history
                frames.append(torch.cat(views, dim=1).numpy())
            save_video(Path(args.videos) / f"episode{i:03d}_{'success' if success else 'failure'}.mp4", frames)

    # built with a seed: robosuite draws some of the scene (Lift's cube size) when it builds the
    # model, so envs built without one differ from each other (and from run to run)
    env_factory = functools.partial(make_env, args.task, image_size=image_size_for(meta, args.image_size),
                                    max_episode_steps=args.max_episode_steps, seed=args.seed)
    result = evaluate_policy(env_factory, policy, backbone, EvalConfig(
        episodes=args.episodes, seed=args.seed, max_episode_steps=args.max_episode_steps,
        num_inference_steps=args.inference_steps, num_envs=args.num_envs, parallel_envs=args.parallel_envs,
        render_only_read_frames=not args.render_every_frame),
        execute=args.execute, device=args.device, on_rollout=on_rollout)
    result["policy"] = str(args.policy)
    result["backbone_provenance"] = meta["backbone"].get("provenance")
    result["command"] = command_record(p, args)
    if args.out:
        atomic_write_json(args.out, result)
    print(json.dumps({k: result[k] for k in ("success_rate", "successes", "episodes", "stage_counts") if k in result},
                     indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())

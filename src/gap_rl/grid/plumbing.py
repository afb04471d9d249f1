"""A grid's runs shrunk to minutes: every stage each run would go through, at toy sizes.

``bench/run.py --grid paper --plumbing`` runs each distinct (task, method, backbone, proxy,
...) combination of a grid once, with random-init backbones, two demos, a few optimisation
steps and one or two evaluation episodes. It answers "does every run of this grid get
through demo collection, feature caching, GAP pretraining, training and evaluation on this
machine?" before hours of a GPU go into the real grid; its success rates mean nothing.

What a run computes stays what its grid says (task, method, backbone, proxy task and terms,
entities, frames, pooler, history, horizon, ...); only budgets and sizes change. The
shrunk configs are new run configs with their own ids, so their results go to
``<results-root>/<grid>_plumbing/`` and never mix with the grid's.

Nothing here imports torch or the experiment code.
"""

from __future__ import annotations

from gap_rl.grid.spec import Grid, Run, deep_merge, distinct_runs, get_path

__all__ = ["PLUMBING_SIZES", "PLUMBING_SUFFIX", "plumbing_config", "plumbing_grid"]

PLUMBING_SUFFIX = "_plumbing"

#: merged into every run config. ``input_size`` 112 is a multiple of every ViT patch size
#: (14, 16) and small enough that a random ViT-B encodes a demo in seconds on a CPU.
PLUMBING_SIZES = {
    "weights": None,
    "num_demos": 2,
    "seed": 0,
    "backbone_kwargs": {"input_size": 112},
    "data": {"image_size": 64, "total_demos": 2},
    "proxy": {"num_demos": 2, "steps": 3, "batch_size": 4, "policy_steps": 3},
    "adapter": {"hidden_channels": 16},
    "policy": {"down_dims": [16, 32, 64], "step_embed_dim": 32},
    "train": {"steps": 3, "epochs": None, "schedule_steps": None, "batch_size": 4, "checkpoint_every": 2},
    "eval": {"episodes": 1, "max_episode_steps": 20},
}
_STEPS = PLUMBING_SIZES["train"]["steps"]


def plumbing_config(cfg: dict) -> dict:
    """``cfg`` at :data:`PLUMBING_SIZES`; a run that takes snapshots or batches its evaluation
    still does, at the smallest size that exercises it."""
    small = deep_merge(cfg, PLUMBING_SIZES)
    if get_path(cfg, "train.snapshot_at", default=None):
        small["train"]["snapshot_at"] = [_STEPS - 1]
    envs = get_path(cfg, "eval.num_envs", default=1)
    if envs and envs > 1:
        small["eval"].update(num_envs=2, episodes=2)
    return small


def plumbing_grid(grid: Grid, runs: list[Run] | None = None) -> Grid:
    """``runs`` (default: all of ``grid``'s) shrunk by :func:`plumbing_config`, each distinct
    shrunk config once, in the grid's order, as the grid ``<name>_plumbing``."""
    shrunk = distinct_runs([plumbing_config(run.config) for run in (grid.runs if runs is None else runs)])
    return Grid(name=grid.name + PLUMBING_SUFFIX, source=grid.source, runs=shrunk,
                description=f"{grid.name} at plumbing sizes (random-init backbones, toy budgets): "
                            "checks every run gets through; its numbers mean nothing",
                report=grid.report)

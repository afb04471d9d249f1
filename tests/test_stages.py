"""Task stages: latched in order, written by the env, reached by the scripted experts."""

import dataclasses

import pytest
import torch

from gap_rl.envs import SHIPPED_TASKS, make_env
from gap_rl.envs.experts import make_expert, run_episode
from gap_rl.envs.stages import Stage, StageTracker, stage_flags, stage_names, stages_for


def _tracker():
    return StageTracker((
        Stage("touched", lambda src, _: src["touch"]),
        Stage("held", lambda src, reached: reached["touched"] and src["grip"]),
    ))


def test_a_stage_stays_reached_and_a_later_one_may_need_it():
    tracker = _tracker()
    assert tracker.update({"touch": False, "grip": True}).tolist() == [False, False]  # held needs touched
    assert tracker.update({"touch": True, "grip": True}).tolist() == [True, True]  # reached now counts at once
    assert tracker.update({"touch": False, "grip": False}).tolist() == [True, True]  # kept raised
    tracker.reset()
    assert tracker.flags().tolist() == [False, False]
    assert tracker.names == ("touched", "held")


def test_stage_names_must_be_unique():
    with pytest.raises(ValueError, match="unique"):
        StageTracker((Stage("a", lambda *_: True), Stage("a", lambda *_: True)))


def test_every_shipped_task_has_stages_and_variants_share_them():
    for spec in SHIPPED_TASKS.values():
        assert stage_names(spec), spec.name
    assert stage_names(SHIPPED_TASKS["stack_cube_ee_zoom"]) == stage_names(SHIPPED_TASKS["stack_cube"])
    assert stages_for(dataclasses.replace(SHIPPED_TASKS["lift"], sim_id="NoSuchScene")) == ()


def test_a_maniskill_stage_names_the_missing_evaluate_key():
    check = stages_for(SHIPPED_TASKS["stack_cube"])[0].check
    assert check({"is_cubeA_grasped": torch.tensor([True])}, {}) is True
    with pytest.raises(KeyError, match="is_cubeA_grasped"):
        check({"success": torch.tensor([False])}, {})


@pytest.mark.slow
@pytest.mark.parametrize("task", ["lift", "can", "square", "stack_cube"])
def test_the_expert_reaches_every_stage_in_order_before_success(task):
    env = make_env(task, image_size=32, seed=0)
    try:
        reset = env.reset()
        traj, success = run_episode(env, make_expert(task, env), seed=0)
        still = env.reset()
        for _ in range(5):  # an arm that does not move reaches no stage
            still["action"] = torch.as_tensor(env.backend.still_action())
            still = env.step(still)["next"]
    finally:
        env.close()
    assert success
    names = stage_names(SHIPPED_TASKS[task])
    assert not stage_flags(reset, names).any() and not stage_flags(still, names).any()
    assert list(reset["stages"].keys()) == list(names)
    flags = stage_flags(traj["next"], names)
    assert flags.shape == (traj.shape[0], len(names))
    assert (flags[1:].int() >= flags[:-1].int()).all()  # once raised, kept raised
    first = [int(flags[:, k].nonzero()[0, 0]) for k in range(flags.shape[1])]
    success_step = int(traj["next", "success"].reshape(-1).nonzero()[0, 0])
    assert first == sorted(first) and first[-1] <= success_step, (first, success_step)
    assert first[0] > 0  # nothing is reached at the first step

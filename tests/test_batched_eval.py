"""Batched evaluation runs the same seeded episodes as the serial one."""

import functools

import pytest
import torch
from torchrl.data import Binary, Composite

from gap_rl.config import EvalConfig
from gap_rl.loops.evaluate import evaluate_policy
from gap_rl.methods import build_policy
from gap_rl.models.backbones.factory import backbone_from_config

from _dummy_env import TwoCameraEnv

pytestmark = pytest.mark.usefixtures("quiet_random_init")
CAMS = ("agentview", "wrist")
TINY = {"name": "resnet18", "input_size": 32, "stages": 1, "init_seed": 0}


class ActionScoredEnv(TwoCameraEnv):
    """Succeeds (and ends) at the first step whose first two actions exceed a threshold drawn
    from the seed at reset: the outcome depends on the seed and on the policy's noise.
    One stage, ``"half_way"``: both actions once over half the threshold (kept raised)."""

    def __init__(self):
        super().__init__(size=32, success_after=10**9)  # (only for the success entry of the spec)
        self.observation_spec["stages"] = Composite(half_way=Binary(n=1, shape=(1,), dtype=torch.bool))

    def _reset(self, tensordict=None):
        out = super()._reset(tensordict)
        self.threshold = 0.2 + 0.8 * float(torch.rand(1, generator=self.rng, device="cpu"))
        self.half_way = False
        out["stages", "half_way"] = torch.tensor([False])
        return out

    def _step(self, tensordict):
        out = super()._step(tensordict)
        worst = float(tensordict["action"][:2].min())
        success = worst > self.threshold
        self.half_way |= worst > self.threshold / 2
        for key in ("done", "terminated", "success"):
            out[key] = torch.tensor([success])
        out["reward"] = torch.tensor([float(success)])
        out["stages", "half_way"] = torch.tensor([self.half_way])
        return out


def _tiny_policy(action_dim=7, proprio_dim=9):
    torch.manual_seed(0)
    return build_policy("ss", cameras=CAMS, channels=64, proprio_dim=proprio_dim, action_dim=action_dim,
                        adapter_cfg={"num_keypoints": 4, "hidden_channels": 8},
                        policy_cfg={"down_dims": (16, 32), "step_embed_dim": 16})


def _evaluate(factory, policy, backbone, execute=8, **cfg):
    actions = {}
    result = evaluate_policy(factory, policy, backbone, EvalConfig(num_inference_steps=2, **cfg), execute=execute,
                             on_rollout=lambda i, rollout, success: actions.__setitem__(i, rollout["action"]))
    return result, [actions[i] for i in range(len(actions))]


def test_two_envs_give_the_serial_episodes_and_success_list():
    backbone, policy = backbone_from_config(TINY), _tiny_policy()
    cfg = dict(episodes=5, seed=40, max_episode_steps=6, execute=2)  # waves of 2, 2 and 1 (+ one idle env)
    serial, serial_actions = _evaluate(ActionScoredEnv, policy, backbone, **cfg)
    batched, batched_actions = _evaluate(ActionScoredEnv, policy, backbone, num_envs=2, **cfg)
    assert 0 < serial["successes"] < 5, serial["episode_success"]  # a mixed outcome: the comparison can fail
    assert batched["episode_success"] == serial["episode_success"]
    assert batched["episode_lengths"] == serial["episode_lengths"]
    assert (batched["num_envs"], serial["num_envs"]) == (2, 1)
    # each episode's stages are its own (the last step's flags), batched or not
    assert serial["stage_names"] == batched["stage_names"] == ["half_way"]
    assert batched["episode_stages"] == serial["episode_stages"]
    assert serial["stage_counts"] == {"half_way": sum(s[0] for s in serial["episode_stages"])}
    assert all(s == [True] for s, ok in zip(serial["episode_stages"], serial["episode_success"]) if ok)
    # graded: some failed episode got half way, or some did not (the flags are not all one value)
    assert len({tuple(s) for s in serial["episode_stages"]}) == 2, serial["episode_stages"]
    for a, b in zip(serial_actions, batched_actions):  # equal up to batched-kernel rounding
        torch.testing.assert_close(a, b, atol=1e-5, rtol=0)


def test_an_episode_depends_on_its_own_seed_not_on_the_episodes_before_it():
    backbone, policy = backbone_from_config(TINY), _tiny_policy()
    _, from_40 = _evaluate(ActionScoredEnv, policy, backbone, episodes=3, seed=40, max_episode_steps=6)
    _, from_41 = _evaluate(ActionScoredEnv, policy, backbone, episodes=2, seed=41, max_episode_steps=6)
    for a, b in zip(from_40[1:], from_41):
        assert torch.equal(a, b)


def test_batched_evaluation_needs_a_factory_and_consecutive_seeds():
    backbone, policy = backbone_from_config(TINY), _tiny_policy()
    with pytest.raises(ValueError, match="num_envs=2 needs a function building one env"):
        evaluate_policy(TwoCameraEnv(), policy, backbone, EvalConfig(num_envs=2))

    class HashedSeeds(TwoCameraEnv):
        set_seed = TwoCameraEnv.__mro__[1].set_seed  # TorchRL's default: the next seed is a hash

    with pytest.raises(ValueError, match=r"needs each env's set_seed\(s\) to return s \+ 1"):
        evaluate_policy(HashedSeeds, policy, backbone, EvalConfig(num_envs=2, episodes=2, max_episode_steps=2))


@pytest.mark.slow
def test_robosuite_lift_in_two_envs_matches_the_serial_path():
    """Lift at 32 px, 2 episodes of 8 steps: once episode after episode in one env, once in a
    SerialEnv of 2. The envs are built with a seed: robosuite draws Lift's cube size when it
    builds the model, so unseeded envs differ from each other by ~1e-4 m whatever the
    episode seed."""
    from gap_rl.envs import TASKS, make_env

    spec = TASKS["lift"]
    backbone, policy = backbone_from_config(TINY), _tiny_policy(spec.action_dim, spec.proprio_dim)
    factory = functools.partial(make_env, "lift", image_size=32, max_episode_steps=8, seed=7)
    cfg = dict(episodes=2, seed=7, max_episode_steps=8)
    serial, serial_actions = _evaluate(factory, policy, backbone, **cfg)
    batched, batched_actions = _evaluate(factory, policy, backbone, num_envs=2, **cfg)
    assert batched["episode_success"] == serial["episode_success"]
    assert batched["episode_lengths"] == serial["episode_lengths"] == [8, 8]
    assert serial["stage_names"] == ["cube_grasped"]
    assert batched["episode_stages"] == serial["episode_stages"]
    for a, b in zip(serial_actions, batched_actions):
        torch.testing.assert_close(a, b, atol=1e-5, rtol=0)

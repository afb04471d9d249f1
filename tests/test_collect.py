"""Demo collection loop with a fake env/expert: success filter, resume, repeatability."""

import json
import os
import subprocess
import sys
from pathlib import Path
from types import MappingProxyType

import h5py
import numpy as np
import pytest
import torch
from tensordict import TensorDict

from gap_rl.cli import collect as collect_cli
from gap_rl.collect import collect
from gap_rl.data import DemoWriter, collection, read_demos

S = 16


class FakeSpec:
    sim_id = "FakeLift"
    simulator = "robosuite"
    cameras = MappingProxyType({"agentview": "agentview", "wrist": "robot0_eye_in_hand"})
    entities = ("cube", "gripper")
    max_episode_steps = 8


class FakeEnv:
    def __init__(self, image_size, masks):
        self.image_size, self.masks, self.closed = image_size, masks, False

    def close(self):
        self.closed = True


def fake_rollout(env, expert, seed):
    """Deterministic in the seed; fails when seed % 3 == 1; shaped like a TorchRL rollout."""
    g = torch.Generator().manual_seed(seed)
    T = 3 + seed % 4
    td = TensorDict(
        {
            "agentview": {"pixels": torch.randint(0, 256, (T, S, S, 3), generator=g, dtype=torch.uint8)},
            "wrist": {"pixels": torch.randint(0, 256, (T, S, S, 3), generator=g, dtype=torch.uint8)},
            "observation": torch.randn(T, 9, generator=g),
            "action": torch.randn(T, 7, generator=g),
            "state": torch.randn(T, 4, generator=g, dtype=torch.float64),
            "success": torch.zeros(T, 1, dtype=torch.bool),
            "done": torch.zeros(T, 1, dtype=torch.bool),  # flag of the obs at t: False in a rollout
            "terminated": torch.zeros(T, 1, dtype=torch.bool),
            "next": {"reward": torch.rand(T, 1, generator=g), "done": torch.arange(T)[:, None] == T - 1,
                     "success": torch.ones(T, 1, dtype=torch.bool)},
        },
        batch_size=[T],
    )
    if env.masks:
        td["agentview", "masks"] = torch.rand(T, 2, S, S, generator=g) > 0.5
    return td, seed % 3 != 1


class Recorder:
    """Factories and runner that log calls and can be told to raise on the n-th episode."""

    def __init__(self, interrupt_at=None, always_fail=False):
        self.seeds, self.envs, self.interrupt_at, self.always_fail = [], [], interrupt_at, always_fail

    def env_factory(self, task, *, image_size, masks, max_episode_steps, seed):
        env = FakeEnv(image_size, masks)
        self.envs.append(env)
        return env

    def expert_factory(self, task, env):
        return object()

    def runner(self, env, expert, seed):
        if self.interrupt_at is not None and len(self.seeds) == self.interrupt_at:
            raise KeyboardInterrupt
        self.seeds.append(seed)
        td, ok = fake_rollout(env, expert, seed)
        return td, ok and not self.always_fail

    def kwargs(self):
        return dict(env_factory=self.env_factory, expert_factory=self.expert_factory,
                    episode_runner=self.runner, task_spec=FakeSpec(), progress=False)


def file_contents(path):
    with h5py.File(path, "r") as f:
        has_masks = "agentview_masks" in f["data/demo_0/obs"]
    eps = read_demos(path, with_masks=has_masks)
    with h5py.File(path, "r") as f:
        seeds = [int(f[f"data/demo_{i}"].attrs["seed"]) for i in range(len(eps))]
        tries = int(f["data"].attrs["collect_tries"])
    return eps, seeds, tries


def assert_same_files(a, b):
    ea, sa, ta = file_contents(a)
    eb, sb, tb = file_contents(b)
    assert sa == sb and ta == tb and len(ea) == len(eb)
    for x, y in zip(ea, eb):
        assert set(x.keys(True, True)) == set(y.keys(True, True))
        for k in x.keys(True, True):
            assert torch.equal(x.get(k), y.get(k)), k


def test_collect_keeps_only_successes_and_records_seeds(tmp_path):
    rec = Recorder()
    out = tmp_path / "can.hdf5"
    report = collect("can", 4, out, seed=10, image_size=S, masks=True, max_tries=20, **rec.kwargs())
    # seeds 10.. ; seed % 3 == 1 fails -> 10 (fail), 11, 12, 13 (fail), 14, 15
    assert rec.seeds == [10, 11, 12, 13, 14, 15]
    assert report.complete and report.num_demos == 4 and report.new_demos == 4
    assert report.tries == 6 and report.total_tries == 6
    assert rec.envs[0].closed
    eps, seeds, tries = file_contents(out)
    assert seeds == [11, 12, 14, 15] and tries == 6
    expected, _ = fake_rollout(FakeEnv(S, True), None, 12)
    assert torch.equal(eps[1]["agentview", "pixels"], expected["agentview", "pixels"])
    assert torch.equal(eps[1]["agentview", "masks"], expected["agentview", "masks"])
    assert torch.equal(eps[1]["reward"], expected["next", "reward"])
    assert eps[1]["done"][-1].item() and not eps[1]["done"][0].item()
    with h5py.File(out, "r") as f:
        assert f["data/demo_0/obs/agentview_masks"].attrs["entities"] == '["cube", "gripper"]'
        assert "terminated" not in f["data/demo_0/obs"] and "next" not in f["data/demo_0"]
        env_args = json.loads(f["data"].attrs["env_args"])
        assert env_args["env_name"] == "FakeLift" and env_args["type"] == 1
        assert env_args["env_kwargs"]["cameras"]["wrist"] == "robot0_eye_in_hand"
        assert env_args["env_kwargs"]["image_size"] == S
        assert int(f["data"].attrs["collect_seed"]) == 10
    assert "4/4 demos" in report.summary() and "6 tries" in report.summary()


@pytest.mark.parametrize("progress, tqdm_disable, bar_shown", [(True, None, True), (True, "1", False),
                                                                (False, None, False)])
def test_the_collection_bar_obeys_progress_and_tqdm_disable(tmp_path, progress, tqdm_disable, bar_shown):
    """The grid's ``--no-progress`` reaches a worker's demo collection only through ``TQDM_DISABLE``,
    which tqdm reads at import: hence a fresh interpreter."""
    env = {k: v for k, v in os.environ.items() if k != "TQDM_DISABLE"}
    if tqdm_disable is not None:
        env["TQDM_DISABLE"] = tqdm_disable
    script = (f"import sys; sys.path.insert(0, {str(Path(__file__).parent)!r})\n"
              "from test_collect import Recorder, S\n"
              "from gap_rl.collect import collect\n"
              f"collect('can', 2, {str(tmp_path / 'd.hdf5')!r}, seed=0, image_size=S, masks=False,\n"
              f"        **{{**Recorder().kwargs(), 'progress': {progress}}})\n")
    out = subprocess.run([sys.executable, "-c", script], env=env, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert ("collect can" in out.stderr) == bar_shown, out.stderr


def test_seed_repeatability(tmp_path):
    a, b = tmp_path / "a.hdf5", tmp_path / "b.hdf5"
    collect("can", 3, a, seed=5, image_size=S, masks=False, **Recorder().kwargs())
    collect("can", 3, b, seed=5, image_size=S, masks=False, **Recorder().kwargs())
    assert_same_files(a, b)
    c = tmp_path / "c.hdf5"
    collect("can", 3, c, seed=6, image_size=S, masks=False, **Recorder().kwargs())
    assert file_contents(c)[1] != file_contents(a)[1]


@pytest.mark.parametrize("interrupt_at", [0, 1, 3])
def test_resume_after_interrupt_matches_uninterrupted_run(tmp_path, interrupt_at):
    ref = tmp_path / "ref.hdf5"
    collect("can", 5, ref, seed=0, image_size=S, masks=True, **Recorder().kwargs())

    out = tmp_path / "out.hdf5"
    first = Recorder(interrupt_at=interrupt_at)
    with pytest.raises(KeyboardInterrupt):
        collect("can", 5, out, seed=0, image_size=S, masks=True, **first.kwargs())
    assert first.envs[0].closed
    done_before = len(read_demos(out)) if interrupt_at else 0
    second = Recorder()
    report = collect("can", 5, out, seed=0, image_size=S, masks=True, **second.kwargs())
    assert report.complete and report.new_demos == 5 - done_before
    # the resumed run picks up at the first try that did not finish
    assert second.seeds[0] == interrupt_at
    assert_same_files(ref, out)


def test_resume_cleans_partial_demo_from_a_crash(tmp_path):
    ref = tmp_path / "ref.hdf5"
    collect("can", 4, ref, seed=0, image_size=S, masks=False, **Recorder().kwargs())
    out = tmp_path / "out.hdf5"
    collect("can", 2, out, seed=0, image_size=S, masks=False, **Recorder().kwargs())
    with h5py.File(out, "a") as f:  # a crash mid-write of demo_2 (no num_samples)
        g = f["data"].create_group("demo_2")
        g["actions"] = np.zeros((2, 7), np.float32)
    with pytest.warns(UserWarning, match="partial"):
        report = collect("can", 4, out, seed=0, image_size=S, masks=False, **Recorder().kwargs())
    assert report.removed_partial == ["demo_2"] and report.complete
    assert_same_files(ref, out)


def test_complete_file_is_left_alone(tmp_path):
    out = tmp_path / "x.hdf5"
    collect("can", 2, out, seed=0, image_size=S, masks=False, **Recorder().kwargs())
    rec = Recorder()
    report = collect("can", 2, out, seed=0, image_size=S, masks=False, **rec.kwargs())
    assert report.complete and report.tries == 0 and rec.envs == []


def test_max_tries_and_continuing_count(tmp_path):
    out = tmp_path / "x.hdf5"
    report = collect("can", 2, out, seed=0, image_size=S, masks=False, max_tries=3,
                     **Recorder(always_fail=True).kwargs())
    assert not report.complete and report.tries == 3 and report.num_demos == 0
    assert "INCOMPLETE" in report.summary()
    rec = Recorder()
    report = collect("can", 2, out, seed=0, image_size=S, masks=False, **rec.kwargs())
    assert rec.seeds[0] == 3 and report.total_tries == 3 + report.tries


def test_mismatched_seed_or_options_refused(tmp_path):
    out = tmp_path / "x.hdf5"
    collect("can", 1, out, seed=0, image_size=S, masks=False, **Recorder().kwargs())
    with pytest.raises(ValueError, match="seed"):
        collect("can", 2, out, seed=1, image_size=S, masks=False, **Recorder().kwargs())
    with pytest.raises(ValueError, match="env_args"):
        collect("can", 2, out, seed=0, image_size=32, masks=False, **Recorder().kwargs())
    assert len(read_demos(out)) == 1


def test_cli(tmp_path, monkeypatch, capsys):
    rec = Recorder()
    real = collection.collect  # gap-collect imports it when it runs (its --help imports no PyTorch)

    def with_fakes(*args, **kwargs):
        kwargs.pop("progress")
        return real(*args, **kwargs, **rec.kwargs())

    monkeypatch.setattr(collection, "collect", with_fakes)
    out = tmp_path / "data" / "can.hdf5"
    rc = collect_cli.main(["--task", "can", "--num-demos", "2", "--out", str(out),
                           "--image-size", str(S), "--masks", "--seed", "3", "--max-tries", "9"])
    assert rc == 0 and "2/2 demos" in capsys.readouterr().out
    assert rec.envs[0].masks and rec.envs[0].image_size == S and rec.seeds[0] == 3
    with DemoWriter(out, read_env_args(out)) as w:
        assert len(w) == 2

    rec2 = Recorder(interrupt_at=0)
    monkeypatch.setattr(collection, "collect", lambda *a, **k: real(*a, **{**k, **rec2.kwargs()}))
    rc = collect_cli.main(["--task", "can", "--num-demos", "3", "--out", str(out),
                           "--image-size", str(S), "--masks", "--seed", "3"])
    assert rc == 130 and "Rerun" in capsys.readouterr().err


def read_env_args(path):
    with h5py.File(path, "r") as f:
        return json.loads(f["data"].attrs["env_args"])


def test_garbage_frames_rebuild_the_simulator_and_retry(tmp_path):
    """A GarbageFrameError rebuilds the env and retries the seed; twice in a row skips it."""

    class GarbageFrameError(RuntimeError):
        pass

    built = []

    def env_factory(task, *, image_size, masks, max_episode_steps, seed):
        built.append(FakeEnv(image_size, masks))
        return built[-1]

    def runner(env, expert, seed):
        if (seed == 2 and len(built) == 1) or seed == 3:  # the first env goes bad at 2; seed 3 is bad anywhere
            raise GarbageFrameError("bad frames")
        td, _ = fake_rollout(env, expert, seed)
        return td, True

    with pytest.warns(UserWarning, match="seed 3 skipped"):
        report = collect("fake", 4, tmp_path / "d.hdf5", seed=0, env_factory=env_factory,
                         expert_factory=lambda task, env: object(), episode_runner=runner,
                         task_spec=FakeSpec(), progress=False)
    assert report.complete and report.tries == 5  # seeds 0, 1, 2 (after a rebuild), 3 (skipped), 4
    assert len(built) == 3 and built[0].closed and built[1].closed
    assert file_contents(tmp_path / "d.hdf5")[1] == [0, 1, 2, 4]


def test_a_file_of_reset_scenes_says_so_and_never_mixes_with_demos(tmp_path):
    out = tmp_path / "scenes.hdf5"
    with pytest.raises(ValueError, match=r"frames must be one of \['demos', 'resets'\], got 'reset'"):
        collect("can", 1, out, image_size=S, frames="reset", **Recorder().kwargs())
    collect("can", 2, out, image_size=S, masks=True, frames="resets", **Recorder().kwargs())
    with h5py.File(out, "r") as f:
        assert json.loads(f["data"].attrs["env_args"])["gap_rl"]["frames"] == "resets"
    with pytest.raises(ValueError, match="env_args"):  # demos appended to a file of scenes
        collect("can", 3, out, image_size=S, masks=True, **Recorder().kwargs())
    demos = tmp_path / "demos.hdf5"
    collect("can", 1, demos, image_size=S, masks=True, **Recorder().kwargs())
    with h5py.File(demos, "r") as f:  # demo files keep their layout
        assert "frames" not in json.loads(f["data"].attrs["env_args"])["gap_rl"]


def test_reset_scenes_are_the_tasks_reset_frames_and_no_policy_trains_on_them(tmp_path):
    """ManiSkill StackCube: each scene is one frame, the env's own reset at that seed
    (pixels and masks), the cubes' placements differ between seeds, and the policy's
    data loader refuses the file."""
    from gap_rl.envs import make_env
    from gap_rl.loops.datasets import policy_inputs, require_actions

    out = tmp_path / "scenes.hdf5"
    report = collect("stack_cube_ee", 2, out, seed=5, image_size=32, masks=True, frames="resets", progress=False)
    assert report.complete and report.tries == 2
    scenes = read_demos(out, with_masks=True)
    assert [len(s) for s in scenes] == [1, 1]
    env = make_env("stack_cube_ee", image_size=32, masks=True, seed=5)
    try:
        for seed, scene in zip((5, 6), scenes):
            env.set_seed(seed)
            td = env.reset()
            for cam in ("agentview", "wrist"):
                assert torch.equal(scene[cam, "pixels"][0], td[cam, "pixels"]), (seed, cam)
            assert torch.equal(scene["agentview", "masks"][0], td["agentview", "masks"]), seed
    finally:
        env.close()
    assert not torch.equal(scenes[0]["agentview", "masks"], scenes[1]["agentview", "masks"])
    with pytest.raises(ValueError, match=r"scenes.hdf5: its episodes are 'resets' frames"):
        require_actions(out)
    with pytest.raises(ValueError, match="a policy needs demos"):
        policy_inputs("ss", {"name": "resnet18"}, out, tmp_path / "cache", num_demos=2)

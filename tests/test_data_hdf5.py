"""Demo storage: robomimic HDF5 writer/reader, ManiSkill trajectory reader."""

import json
import os
import signal
import warnings

import h5py
import numpy as np
import pytest
import torch
from tensordict import TensorDict

from gap_rl.data import (
    DemoDataError,
    DemoKeyError,
    DemoWriter,
    dataset_info,
    list_demos,
    make_frame_buffer,
    make_sequence_buffer,
    read_demos,
    read_maniskill_trajectories,
)

H = W = 16
ENTITIES = ["cube", "gripper"]


def make_episode(T: int, seed: int, D: int = 9, A: int = 7, masks: bool = True) -> TensorDict:
    g = torch.Generator().manual_seed(seed)
    agent = {"pixels": torch.randint(0, 256, (T, H, W, 3), generator=g, dtype=torch.uint8)}
    if masks:
        agent["masks"] = torch.rand(T, len(ENTITIES), H, W, generator=g) > 0.5
    done = torch.zeros(T, 1, dtype=torch.bool)
    done[-1] = True
    return TensorDict(
        {
            "agentview": agent,
            "wrist": {"pixels": torch.randint(0, 256, (T, H, W, 3), generator=g, dtype=torch.uint8)},
            "observation": torch.randn(T, D, generator=g),
            "action": torch.randn(T, A, generator=g),
            "state": torch.randn(T, 11, generator=g, dtype=torch.float64),
            "reward": torch.rand(T, 1, generator=g),
            "done": done,
        },
        batch_size=[T],
    )


def write_demos(path, episodes, env_args=None, **kw):
    with DemoWriter(path, env_args or {"env_name": "Toy"}, entities=ENTITIES, **kw) as w:
        for i, ep in enumerate(episodes):
            w.append(ep, seed=i)
    return path


def assert_same_episode(a: TensorDict, b: TensorDict):
    keys_a = set(a.keys(True, True))
    keys_b = set(b.keys(True, True))
    assert keys_a == keys_b, (keys_a, keys_b)
    for k in keys_a:
        assert a.get(k).dtype == b.get(k).dtype, k
        assert torch.equal(a.get(k), b.get(k)), k


# --------------------------------------------------------------------------- round trip

def test_roundtrip_hdf5_to_replay_buffers(tmp_path):
    episodes = [make_episode(T, seed=T) for T in (5, 7, 4)]
    path = write_demos(tmp_path / "demos.hdf5", episodes)
    back = read_demos(path, with_masks=True)
    assert len(back) == 3
    for ep, rd in zip(episodes, back):
        assert_same_episode(ep, rd)

    flat = torch.cat([e.select(("agentview", "pixels"), ("agentview", "masks"), ("wrist", "pixels")) for e in episodes])
    fb = make_frame_buffer(back, batch_size=8, seed=0, scratch_dir=tmp_path / "rb")
    stored = fb[: len(fb)]
    for key in [("agentview", "pixels"), ("agentview", "masks"), ("wrist", "pixels")]:
        assert torch.equal(stored.get(key), flat.get(key)), key

    sb = make_sequence_buffer(back, history=2, horizon=3, batch_size=16, seed=0)
    s = sb.sample()
    for b in range(16):
        e, t = int(s["episode"][b]), int(s["step"][b])
        src = episodes[e]
        T = src.batch_size[0]
        assert torch.equal(s["agentview", "pixels"][b, 1], src["agentview", "pixels"][t])
        assert torch.equal(s["observation"][b, 0], src["observation"][max(t - 1, 0)])
        for k in range(3):
            assert torch.equal(s["action"][b, k], src["action"][min(t + k, T - 1)])


def test_file_layout_is_robomimic(tmp_path):
    path = write_demos(tmp_path / "d.hdf5", [make_episode(4, 0), make_episode(6, 1)],
                       env_args={"env_name": "PickPlaceCan", "type": 1, "env_kwargs": {"x": 1}})
    with h5py.File(path, "r") as f:
        data = f["data"]
        assert json.loads(data.attrs["env_args"])["env_name"] == "PickPlaceCan"
        assert int(data.attrs["total"]) == 10
        g = data["demo_1"]
        assert int(g.attrs["num_samples"]) == 6 and int(g.attrs["seed"]) == 1
        obs = g["obs"]
        assert obs["agentview_image"].dtype == np.uint8 and obs["agentview_image"].shape == (6, H, W, 3)
        assert obs["robot0_eye_in_hand_image"].shape == (6, H, W, 3)
        assert obs["agentview_masks"].shape == (6, 2, H, W) and obs["agentview_masks"].dtype == np.bool_
        assert json.loads(obs["agentview_masks"].attrs["entities"]) == ENTITIES
        assert obs["proprio"].shape == (6, 9)
        assert obs["robot0_eef_pos"].shape == (6, 3)
        assert obs["robot0_eef_quat"].shape == (6, 4)
        assert obs["robot0_gripper_qpos"].shape == (6, 2)
        np.testing.assert_array_equal(
            np.concatenate([obs["robot0_eef_pos"][()], obs["robot0_eef_quat"][()], obs["robot0_gripper_qpos"][()]], 1),
            obs["proprio"][()],
        )
        assert g["actions"].shape == (6, 7) and g["states"].dtype == np.float64
        assert g["rewards"].shape == (6,) and g["dones"].shape == (6,) and g["dones"][-1] == 1
    info = dataset_info(path)
    assert info["mask_entities"] == {"agentview": ENTITIES}
    assert info["cameras"] == {"agentview": "agentview", "wrist": "robot0_eye_in_hand"}
    assert info["lengths"] == [4, 6]


def test_non_9d_proprio_has_no_robomimic_split_and_extra_obs_roundtrip(tmp_path):
    ep = make_episode(3, 0, D=5, masks=False)
    ep.set("object", torch.randn(3, 4))
    ep.set(("agentview", "features"), torch.randn(3, 8, 2, 2))
    path = write_demos(tmp_path / "d.hdf5", [ep])
    with h5py.File(path, "r") as f:
        assert "robot0_eef_pos" not in f["data/demo_0/obs"]
        assert "object" in f["data/demo_0/obs"] and "agentview_features" in f["data/demo_0/obs"]
    (rd,) = read_demos(path, obs_keys=["object", ("agentview", "features")])
    assert torch.equal(rd["observation"], ep["observation"])
    assert torch.equal(rd["object"], ep["object"])
    assert torch.equal(rd["agentview", "features"], ep["agentview", "features"])


# --------------------------------------------------------------------------- real robomimic layout

def write_robomimic_file(path, lengths_by_index, with_images=True):
    """A file laid out like robomimic's image datasets (its key names, no gap_rl marker)."""
    rng = np.random.default_rng(0)
    with h5py.File(path, "w") as f:
        data = f.create_group("data")
        data.attrs["env_args"] = json.dumps({"env_name": "PickPlaceCan", "type": 1, "env_kwargs": {}})
        data.attrs["total"] = sum(lengths_by_index.values())
        for idx, T in lengths_by_index.items():
            g = data.create_group(f"demo_{idx}")
            g.attrs["num_samples"] = T
            g.attrs["model_file"] = "<mujoco/>"
            for grp in ("obs", "next_obs"):
                o = g.create_group(grp)
                if with_images:
                    o["agentview_image"] = rng.integers(0, 256, (T, 12, 12, 3), dtype=np.uint8)
                    o["robot0_eye_in_hand_image"] = rng.integers(0, 256, (T, 12, 12, 3), dtype=np.uint8)
                o["robot0_eef_pos"] = rng.normal(size=(T, 3))
                o["robot0_eef_quat"] = rng.normal(size=(T, 4))
                o["robot0_gripper_qpos"] = rng.normal(size=(T, 2))
                o["object"] = rng.normal(size=(T, 14))
            g["actions"] = rng.normal(size=(T, 7))
            g["states"] = rng.normal(size=(T, 71))
            g["rewards"] = np.zeros(T)
            d = np.zeros(T, dtype=np.int64)
            d[-1] = 1
            g["dones"] = d
        mask = f.create_group("mask")
        mask["train"] = np.array([b"demo_0", b"demo_10"])
    return path


def test_reads_real_robomimic_layout(tmp_path):
    # non-contiguous indices, created out of order: must come back as 0, 2, 10
    path = write_robomimic_file(tmp_path / "image.hdf5", {10: 5, 0: 3, 2: 4})
    assert list_demos(path) == ["demo_0", "demo_2", "demo_10"]
    eps = read_demos(path, obs_keys=["object"])
    assert [e.batch_size[0] for e in eps] == [3, 4, 5]
    with h5py.File(path, "r") as f:
        o = f["data/demo_2/obs"]
        expect = np.concatenate([o["robot0_eef_pos"][()], o["robot0_eef_quat"][()], o["robot0_gripper_qpos"][()]], 1)
        img = f["data/demo_2/obs/robot0_eye_in_hand_image"][()]
        actions = f["data/demo_2/actions"][()]
    e = eps[1]
    assert e["observation"].dtype == torch.float32 and e["observation"].shape == (4, 9)
    np.testing.assert_allclose(e["observation"].numpy(), expect.astype(np.float32))
    assert torch.equal(e["wrist", "pixels"], torch.from_numpy(img))
    np.testing.assert_allclose(e["action"].numpy(), actions.astype(np.float32))
    assert e["state"].dtype == torch.float64 and e["state"].shape == (4, 71)
    assert e["done"].dtype == torch.bool and e["done"][-1].item() and not e["done"][0].item()
    assert e["object"].shape == (4, 14)
    # robomimic filter keys
    assert [x.batch_size[0] for x in read_demos(path, filter_key="train")] == [3, 5]
    # a gap_rl writer can append to it (index continues after the largest one)
    with DemoWriter(path, {"env_name": "PickPlaceCan", "type": 1, "env_kwargs": {}}) as w:
        assert w.removed == [] and len(w) == 3
        ep = make_episode(2, 0, masks=False)
        ep["agentview", "pixels"] = torch.zeros(2, 12, 12, 3, dtype=torch.uint8)
        ep["wrist", "pixels"] = torch.zeros(2, 12, 12, 3, dtype=torch.uint8)
        ep["state"] = torch.zeros(2, 71, dtype=torch.float64)
        assert w.append(ep) == "demo_11"
        assert w.total == 14


# --------------------------------------------------------------------------- demo selection

def test_select_first_and_random(tmp_path):
    lengths = [3, 4, 5, 6, 7, 8]
    path = write_demos(tmp_path / "d.hdf5", [make_episode(T, T, masks=False) for T in lengths])
    first = read_demos(path, num_demos=3)
    assert [e.batch_size[0] for e in first] == [3, 4, 5]
    r0 = [e.batch_size[0] for e in read_demos(path, num_demos=3, select="random", seed=0)]
    r0b = [e.batch_size[0] for e in read_demos(path, num_demos=3, select="random", seed=0)]
    assert r0 == r0b and r0 == sorted(r0) and len(set(r0)) == 3 and set(r0) <= set(lengths)
    draws = {tuple(e.batch_size[0] for e in read_demos(path, num_demos=3, select="random", seed=s)) for s in range(6)}
    assert len(draws) > 1
    assert len(read_demos(path)) == 6
    assert len(read_demos(path, num_demos=6, select="random")) == 6
    with pytest.raises(ValueError):
        read_demos(path, num_demos=2, select="best")


# --------------------------------------------------------------------------- errors

def _msg(excinfo):
    return str(excinfo.value)


def test_error_truncated_file(tmp_path):
    path = write_demos(tmp_path / "d.hdf5", [make_episode(5, 0)])
    raw = path.read_bytes()
    path.write_bytes(raw[: len(raw) // 3])
    with pytest.raises(DemoDataError) as ei:
        read_demos(path)
    assert str(path) in _msg(ei)
    bad = tmp_path / "notes.hdf5"
    bad.write_text("not hdf5")
    with pytest.raises(DemoDataError) as ei:
        read_demos(bad)
    assert str(bad) in _msg(ei)


def test_a_missing_demo_file_is_named_by_every_reader(tmp_path):
    missing = tmp_path / "none.hdf5"
    for read in (read_demos, list_demos, dataset_info):
        with pytest.raises(FileNotFoundError, match=f"{missing}: no such demo file"):
            read(missing)
    assert not missing.exists()  # reading never creates it


def test_error_missing_key(tmp_path):
    path = write_demos(tmp_path / "d.hdf5", [make_episode(5, 0)])
    with h5py.File(path, "a") as f:
        del f["data/demo_0/actions"]
    with pytest.raises(DemoKeyError) as ei:
        read_demos(path)
    assert isinstance(ei.value, KeyError)
    assert str(path) in _msg(ei) and "data/demo_0/actions" in _msg(ei)
    # unknown camera / missing masks / missing extra obs key
    path2 = write_demos(tmp_path / "e.hdf5", [make_episode(5, 0, masks=False)])
    with pytest.raises(DemoKeyError) as ei:
        read_demos(path2, cameras=["agentview", "side"])
    assert "data/demo_0/obs/side_image" in _msg(ei) and str(path2) in _msg(ei)
    with pytest.raises(DemoKeyError) as ei:
        read_demos(path2, with_masks=True)
    assert "masks" in _msg(ei) and str(path2) in _msg(ei)
    with pytest.raises(DemoKeyError) as ei:
        read_demos(path2, obs_keys=["object"])
    assert "data/demo_0/obs/object" in _msg(ei)


def test_error_missing_proprio(tmp_path):
    path = write_robomimic_file(tmp_path / "r.hdf5", {0: 3})
    with h5py.File(path, "a") as f:
        del f["data/demo_0/obs/robot0_eef_quat"]
    with pytest.raises(DemoKeyError) as ei:
        read_demos(path)
    assert str(path) in _msg(ei) and "robot0_eef_quat" in _msg(ei)


@pytest.mark.parametrize(
    "bad, expected",
    [
        (np.zeros((3, 12, 12, 3), dtype=np.float32), "uint8"),
        (np.zeros((3, 12, 12), dtype=np.uint8), "[T, H, W, 3]"),
        (np.zeros((3, 12, 12, 4), dtype=np.uint8), "[T, H, W, 3]"),
        (np.zeros((2, 12, 12, 3), dtype=np.uint8), "3 steps"),
    ],
)
def test_error_wrong_image(tmp_path, bad, expected):
    path = write_robomimic_file(tmp_path / "r.hdf5", {0: 3})
    with h5py.File(path, "a") as f:
        del f["data/demo_0/obs/agentview_image"]
        f["data/demo_0/obs/agentview_image"] = bad
    with pytest.raises(DemoDataError) as ei:
        read_demos(path)
    assert str(path) in _msg(ei) and "data/demo_0/obs/agentview_image" in _msg(ei) and expected in _msg(ei)


def test_error_empty_and_too_few(tmp_path):
    empty = tmp_path / "empty.hdf5"
    with h5py.File(empty, "w") as f:
        f.create_group("data")
    with pytest.raises(DemoDataError) as ei:
        read_demos(empty)
    assert str(empty) in _msg(ei) and "no demonstrations" in _msg(ei)
    nodata = tmp_path / "nodata.hdf5"
    with h5py.File(nodata, "w") as f:
        f.create_group("other")
    with pytest.raises(DemoKeyError) as ei:
        read_demos(nodata)
    assert str(nodata) in _msg(ei) and "data" in _msg(ei)
    path = write_demos(tmp_path / "d.hdf5", [make_episode(3, i, masks=False) for i in range(2)])
    with pytest.raises(DemoDataError) as ei:
        read_demos(path, num_demos=5)
    assert str(path) in _msg(ei) and "5" in _msg(ei) and "only 2" in _msg(ei)
    with pytest.raises(FileNotFoundError):
        read_demos(tmp_path / "missing.hdf5")


def test_writer_rejects_bad_episodes_and_mismatches(tmp_path):
    path = tmp_path / "d.hdf5"
    with DemoWriter(path, {"env_name": "Toy"}, entities=ENTITIES) as w:
        bad = make_episode(3, 0)
        bad["agentview", "pixels"] = bad["agentview", "pixels"].float()
        with pytest.raises(ValueError, match="uint8"):
            w.append(bad)
        with pytest.raises(KeyError, match="action"):
            w.append(make_episode(3, 0).exclude("action"))
        w.append(make_episode(3, 0))
        other = make_episode(3, 1)
        other["wrist", "pixels"] = torch.zeros(3, 8, 8, 3, dtype=torch.uint8)
        with pytest.raises(DemoDataError, match="robot0_eye_in_hand_image"):
            w.append(other)
        assert len(w) == 1 and w.demo_names == ["demo_0"]
    with pytest.raises(DemoDataError, match="env_args"):
        DemoWriter(path, {"env_name": "Other"})
    assert len(read_demos(path)) == 1


# --------------------------------------------------------------------------- crash safety

def test_partial_demo_is_skipped_then_cleaned_and_append_resumes(tmp_path):
    path = write_demos(tmp_path / "d.hdf5", [make_episode(4, 0), make_episode(5, 1)])
    # simulate a write interrupted after some datasets: no num_samples on demo_2
    with h5py.File(path, "a") as f:
        g = f["data"].create_group("demo_2")
        g.create_dataset("obs/agentview_image", data=np.zeros((6, H, W, 3), np.uint8))
        g.create_dataset("actions", data=np.zeros((3, 7), np.float32))
    with pytest.warns(UserWarning, match="partial"):
        assert len(read_demos(path)) == 2
    with pytest.warns(UserWarning, match="demo_2"):
        w = DemoWriter(path, {"env_name": "Toy"}, entities=ENTITIES)
    with w:
        assert w.removed == ["demo_2"] and len(w) == 2 and w.total == 9
        assert w.append(make_episode(6, 2)) == "demo_2"
        assert w.total == 15
    eps = read_demos(path, with_masks=True)
    assert [e.batch_size[0] for e in eps] == [4, 5, 6]
    assert_same_episode(eps[2], make_episode(6, 2))
    with h5py.File(path, "r") as f:
        assert int(f["data"].attrs["total"]) == 15


def test_failure_during_append_leaves_no_partial_group(tmp_path, monkeypatch):
    path = write_demos(tmp_path / "d.hdf5", [make_episode(4, 0)])
    w = DemoWriter(path, {"env_name": "Toy"}, entities=ENTITIES)
    real = h5py.Group.create_dataset
    calls = {"n": 0}

    def flaky(self, *a, **k):
        calls["n"] += 1
        if calls["n"] == 3:
            raise OSError("disk full (simulated)")
        return real(self, *a, **k)

    monkeypatch.setattr(h5py.Group, "create_dataset", flaky)
    with pytest.raises(OSError, match="simulated"):
        w.append(make_episode(5, 1))
    monkeypatch.setattr(h5py.Group, "create_dataset", real)
    assert w.demo_names == ["demo_0"] and w.total == 4
    assert w.append(make_episode(5, 1)) == "demo_1"
    w.close()
    assert [e.batch_size[0] for e in read_demos(path)] == [4, 5]


def test_ctrl_c_during_append_waits_for_complete_demo(tmp_path, monkeypatch):
    path = tmp_path / "d.hdf5"
    w = DemoWriter(path, {"env_name": "Toy"}, entities=ENTITIES)
    real = h5py.Group.create_dataset
    sent = {"done": False}

    def interrupting(self, *a, **k):
        if not sent["done"]:
            sent["done"] = True
            os.kill(os.getpid(), signal.SIGINT)
        return real(self, *a, **k)

    monkeypatch.setattr(h5py.Group, "create_dataset", interrupting)
    # Python's own Ctrl-C handler, whatever this process inherited (a shell's background
    # job starts with SIGINT ignored, and then the held-back interrupt is rightly dropped)
    inherited = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        with pytest.raises(KeyboardInterrupt):
            w.append(make_episode(5, 0))
    finally:
        signal.signal(signal.SIGINT, inherited)
    monkeypatch.setattr(h5py.Group, "create_dataset", real)
    w.close()
    (ep,) = read_demos(path, with_masks=True)
    assert_same_episode(ep, make_episode(5, 0))


# --------------------------------------------------------------------------- ManiSkill

def write_maniskill(path, specs, seg_ids=(3, 7), with_json=True):
    """ManiSkill3 recorder layout: traj_<k> groups, T actions, T+1 obs/env_states."""
    rng = np.random.default_rng(1)
    episodes = []
    with h5py.File(path, "w") as f:
        for k, (T, success) in specs.items():
            g = f.create_group(f"traj_{k}")
            g["actions"] = rng.normal(size=(T, 8)).astype(np.float32)
            g["terminated"] = np.array([False] * (T - 1) + [success])
            g["truncated"] = np.array([False] * (T - 1) + [not success])
            g["success"] = np.array([False] * (T - 1) + [success])
            g["rewards"] = rng.normal(size=T).astype(np.float32)
            es = g.create_group("env_states")
            es["actors/cube"] = rng.normal(size=(T + 1, 13)).astype(np.float32)
            es["articulations/panda"] = rng.normal(size=(T + 1, 31)).astype(np.float32)
            obs = g.create_group("obs")
            obs["agent/qpos"] = rng.normal(size=(T + 1, 9)).astype(np.float32)
            obs["agent/qvel"] = rng.normal(size=(T + 1, 9)).astype(np.float32)
            obs["extra/tcp_pose"] = rng.normal(size=(T + 1, 7)).astype(np.float32)
            for cam in ("base_camera", "hand_camera"):
                obs[f"sensor_data/{cam}/rgb"] = rng.integers(0, 256, (T + 1, 10, 10, 3), dtype=np.uint8)
                obs[f"sensor_data/{cam}/segmentation"] = rng.choice(
                    np.array([0, *seg_ids, 9], np.int16), size=(T + 1, 10, 10, 1))
            obs["sensor_param/base_camera/intrinsic_cv"] = np.zeros((T + 1, 3, 3), np.float32)
    if with_json:
        meta = {
            "env_info": {"env_id": "PickCube-v1", "env_kwargs": {"obs_mode": "rgb+segmentation"},
                         "max_episode_steps": 50},
            "episodes": [
                {"episode_id": k, "episode_seed": k, "elapsed_steps": T, "success": success,
                 "control_mode": "pd_ee_delta_pose", "reset_kwargs": {"seed": k}}
                for k, (T, success) in specs.items()
            ],
        }
        path.with_suffix(".json").write_text(json.dumps(meta))
    return path


def test_maniskill_reader(tmp_path):
    path = write_maniskill(tmp_path / "trajectory.rgb.h5", {0: (4, True), 1: (3, False), 10: (5, True), 2: (6, True)})
    eps = read_maniskill_trajectories(path, with_masks=True, segmentation_ids={"cube": 3, "gripper": [7, 9]})
    assert [e.batch_size[0] for e in eps] == [4, 3, 6, 5]  # numeric order: traj_0, 1, 2, 10
    e = eps[0]
    with h5py.File(path, "r") as f:
        g = f["traj_0"]
        rgb = g["obs/sensor_data/base_camera/rgb"][()]
        seg = g["obs/sensor_data/hand_camera/segmentation"][()][..., 0]
        qpos, qvel = g["obs/agent/qpos"][()], g["obs/agent/qvel"][()]
        cube, panda = g["env_states/actors/cube"][()], g["env_states/articulations/panda"][()]
        actions = g["actions"][()]
    # obs has T+1 entries; frame i pairs with action i, the final obs is dropped
    assert torch.equal(e["agentview", "pixels"], torch.from_numpy(rgb[:4]))
    assert e["wrist", "pixels"].shape == (4, 10, 10, 3)
    assert e["wrist", "masks"].shape == (4, 2, 10, 10) and e["wrist", "masks"].dtype == torch.bool
    assert torch.equal(e["wrist", "masks"][:, 0], torch.from_numpy(seg[:4] == 3))
    assert torch.equal(e["wrist", "masks"][:, 1], torch.from_numpy((seg[:4] == 7) | (seg[:4] == 9)))
    assert torch.equal(e["observation"], torch.from_numpy(np.concatenate([qpos[:4], qvel[:4]], 1)))
    assert torch.equal(e["action"], torch.from_numpy(actions))
    assert e["state"].dtype == torch.float64
    np.testing.assert_array_equal(e["state"].numpy(), np.concatenate([cube[:4], panda[:4]], 1).astype(np.float64))
    assert e["done"].squeeze(-1).tolist() == [False, False, False, True]
    assert e["reward"].shape == (4, 1)

    ok = read_maniskill_trajectories(path, only_success=True, proprio_keys=("extra/tcp_pose",))
    assert [x.batch_size[0] for x in ok] == [4, 6, 5] and ok[0]["observation"].shape == (4, 7)
    two = read_maniskill_trajectories(path, num_demos=2, select="random", seed=3, only_success=True)
    assert len(two) == 2
    # custom camera map, one camera only
    only = read_maniskill_trajectories(path, cameras=["front"], camera_map={"base_camera": "front"})
    assert set(only[0].keys()) >= {"front"} and "wrist" not in only[0].keys()
    # the episodes go straight into a sequence buffer
    rb = make_sequence_buffer(eps, horizon=4, batch_size=4, seed=0)
    assert rb.sample()["action"].shape == (4, 4, 8)


def test_maniskill_errors(tmp_path):
    path = write_maniskill(tmp_path / "t.h5", {0: (3, True)}, with_json=False)
    with pytest.raises(ValueError, match="segmentation_ids"):
        read_maniskill_trajectories(path, with_masks=True)
    with pytest.raises(DemoKeyError) as ei:
        read_maniskill_trajectories(path, cameras=["agentview", "side"])
    assert str(path) in str(ei.value) and "traj_0/obs/sensor_data/side" in str(ei.value)
    with pytest.raises(DemoKeyError) as ei:
        read_maniskill_trajectories(path, proprio_keys=("agent/tcp",))
    assert "traj_0/obs/agent/tcp" in str(ei.value)
    with pytest.raises(DemoDataError) as ei:
        read_maniskill_trajectories(path, num_demos=4)
    assert str(path) in str(ei.value) and "only 1" in str(ei.value)
    with h5py.File(path, "a") as f:
        del f["traj_0/obs/sensor_data/base_camera/rgb"]
        f["traj_0/obs/sensor_data/base_camera/rgb"] = np.zeros((7, 10, 10, 3), np.uint8)
    with pytest.raises(DemoDataError) as ei:
        read_maniskill_trajectories(path)
    assert "traj_0/obs/sensor_data/base_camera/rgb" in str(ei.value) and "T+1=4" in str(ei.value)
    empty = tmp_path / "empty.h5"
    h5py.File(empty, "w").close()
    with pytest.raises(DemoDataError, match="no traj_"):
        read_maniskill_trajectories(empty)



def _write_then_die(path, where):
    """In a forked child: write 2 demos, then SIGKILL itself while writing the third."""
    w = DemoWriter(path, {"env_name": "Toy"}, entities=ENTITIES)
    w.append(make_episode(4, 0))
    w.append(make_episode(5, 1))

    def die(*a, **k):
        os.kill(os.getpid(), signal.SIGKILL)

    if where == "dataset":  # in the middle of demo_2's datasets
        real, n = h5py.Group.create_dataset, [0]

        def create(self, *a, **k):
            n[0] += 1
            if n[0] == 3:
                die()
            return real(self, *a, **k)

        h5py.Group.create_dataset = create
    else:  # demo_2's data flushed, completion marker not yet written
        real_flush = h5py.File.flush

        def flush(self):
            real_flush(self)
            die()

        h5py.File.flush = flush
    w.append(make_episode(6, 2))


@pytest.mark.skipif(not hasattr(os, "fork"), reason="needs os.fork")
@pytest.mark.parametrize("where", ["dataset", "before_marker"])
def test_hard_kill_mid_write_keeps_earlier_demos(tmp_path, where):
    path = tmp_path / "d.hdf5"
    pid = os.fork()
    if pid == 0:  # child
        try:
            _write_then_die(path, where)
        finally:
            os._exit(3)  # only reached if the kill did not happen
    _, status = os.waitpid(pid, 0)
    assert os.WIFSIGNALED(status) and os.WTERMSIG(status) == signal.SIGKILL
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # a partial demo_2 may or may not have reached the disk
        assert [e.batch_size[0] for e in read_demos(path)] == [4, 5]
        w = DemoWriter(path, {"env_name": "Toy"}, entities=ENTITIES)
    with w:
        if where == "before_marker":  # the flushed, unmarked group was on disk and is gone
            assert w.removed == ["demo_2"]
        assert len(w) == 2 and w.total == 9
        assert w.append(make_episode(6, 2)) == "demo_2"
    eps = read_demos(path, with_masks=True)
    assert [e.batch_size[0] for e in eps] == [4, 5, 6]
    assert_same_episode(eps[0], make_episode(4, 0))
    assert_same_episode(eps[2], make_episode(6, 2))

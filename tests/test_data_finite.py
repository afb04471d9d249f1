"""NaN / Inf in actions, proprio or states: refused when read (robomimic and ManiSkill
files) and when written, with the file, the demo, the key and the first bad index."""

import h5py
import numpy as np
import pytest

from gap_rl.data import DemoDataError, DemoWriter, read_demos, read_maniskill_trajectories
from gap_rl.data._common import check_finite
from test_data_hdf5 import ENTITIES, make_episode, write_demos, write_maniskill


def _poison(path, key, index, value=np.nan):
    with h5py.File(path, "a") as f:
        data = f[key][()]
        data[index] = value
        del f[key]
        f[key] = data


@pytest.mark.parametrize(
    "key,index,value,kind",
    [
        ("data/demo_1/actions", (3, 2), np.nan, "NaN"),
        ("data/demo_1/obs/proprio", (0, 4), np.inf, "+Inf"),
        ("data/demo_1/states", (5, 0), -np.inf, "-Inf"),
    ],
)
def test_reader_refuses_non_finite(tmp_path, key, index, value, kind):
    path = write_demos(tmp_path / "d.hdf5", [make_episode(6, i, masks=False) for i in range(3)])
    _poison(path, key, index, value)
    with pytest.raises(DemoDataError) as ei:
        read_demos(path)
    msg = str(ei.value)
    assert str(path) in msg and key in msg and kind in msg and str(list(index)) in msg and "step" in msg
    assert ei.value.key == key
    read_demos(path, num_demos=1)  # the clean demo_0 still loads


def test_reader_checks_robomimic_proprio_keys_and_skips_states_when_not_loaded(tmp_path):
    path = write_demos(tmp_path / "d.hdf5", [make_episode(4, 0, masks=False)])
    with h5py.File(path, "a") as f:
        del f["data/demo_0/obs/proprio"]  # robomimic's own files: the split keys only
    _poison(path, "data/demo_0/obs/robot0_eef_quat", (2, 1))
    with pytest.raises(DemoDataError, match=r"data/demo_0/obs/robot0_eef_quat.*NaN at index \[2, 1\]"):
        read_demos(path)

    path = write_demos(tmp_path / "s.hdf5", [make_episode(4, 0, masks=False)])
    _poison(path, "data/demo_0/states", (1, 1))
    with pytest.raises(DemoDataError, match="data/demo_0/states"):
        read_demos(path)
    (ep,) = read_demos(path, with_state=False)
    assert "state" not in ep.keys()


@pytest.mark.parametrize("entry,index", [("action", (2, 1)), ("observation", (0, 0)), ("state", (3, 7))])
def test_writer_refuses_non_finite_and_writes_nothing(tmp_path, entry, index):
    path = tmp_path / "d.hdf5"
    with DemoWriter(path, {"env_name": "Toy"}, entities=ENTITIES) as w:
        w.append(make_episode(4, 0))
        bad = make_episode(5, 1)
        bad.get(entry)[index] = float("inf")
        with pytest.raises(DemoDataError) as ei:
            w.append(bad)
        msg = str(ei.value)
        assert str(path) in msg and f"[{entry}]" in msg and "Inf" in msg and str(list(index)) in msg
        assert "data/demo_1" in msg and "nothing written" in msg
        assert w.demo_names == ["demo_0"] and w.total == 4
        assert w.append(make_episode(5, 2)) == "demo_1"
    assert [e.batch_size[0] for e in read_demos(path)] == [4, 5]


@pytest.mark.parametrize(
    "key,index,kwargs",
    [
        ("traj_1/actions", (1, 3), {}),
        ("traj_1/obs/agent/qvel", (2, 0), {}),
        ("traj_1/env_states/actors/cube", (0, 5), {}),
        ("traj_1/obs/extra/tcp_pose", (1, 6), {"proprio_keys": ("extra/tcp_pose",)}),
    ],
)
def test_maniskill_reader_refuses_non_finite(tmp_path, key, index, kwargs):
    path = write_maniskill(tmp_path / "t.h5", {0: (3, True), 1: (4, True)})
    _poison(path, key, index)
    with pytest.raises(DemoDataError) as ei:
        read_maniskill_trajectories(path, **kwargs)
    msg = str(ei.value)
    assert str(path) in msg and key in msg and "NaN" in msg and str(list(index)) in msg
    assert len(read_maniskill_trajectories(path, num_demos=1, **kwargs)) == 1


def test_maniskill_dropped_final_entry_is_not_checked(tmp_path):
    # obs/env_states have T+1 entries; the last one (after the final action) is never loaded
    path = write_maniskill(tmp_path / "t.h5", {0: (3, True)})
    _poison(path, "traj_0/obs/agent/qpos", (3, 0))
    _poison(path, "traj_0/env_states/articulations/panda", (3, 2))
    (ep,) = read_maniskill_trajectories(path)
    assert ep["observation"].isfinite().all() and ep["state"].isfinite().all()


def test_check_finite_passes_integers_and_finite_floats():
    check_finite(np.arange(6).reshape(3, 2), "f.hdf5", "k")
    check_finite(np.zeros((3, 2), np.float32), "f.hdf5", "k")
    with pytest.raises(DemoDataError, match=r"f.hdf5 \[k\]: .*NaN at index \[1, 0\] \(step 1, first of 2"):
        check_finite(np.array([[0.0, 1.0], [np.nan, np.nan]]), "f.hdf5", "k")

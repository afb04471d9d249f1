import json

import pytest
import torch

from gap_rl.models.adapters.io import build_adapter, load_adapters, save_adapters

KW = dict(in_channels=8, num_keypoints=4, hidden_channels=4)


def test_round_trip_per_camera_weights(tmp_path):
    adapters = {cam: build_adapter("keypoint", **KW) for cam in ("agentview", "wrist")}
    save_adapters(tmp_path, adapters, {"kind": "keypoint", "kwargs": KW, "entities": {"agentview": ["robot", "cube"]}})
    loaded, meta = load_adapters(tmp_path)
    assert meta["cameras"] == ["agentview", "wrist"] and meta["entities"]["agentview"] == ["robot", "cube"]
    for cam in adapters:
        for (k, a), (_, b) in zip(adapters[cam].state_dict().items(), loaded[cam].state_dict().items()):
            assert torch.equal(a, b), k
    assert not torch.equal(loaded["agentview"].conv[0].weight, loaded["wrist"].conv[0].weight)
    assert not list(tmp_path.glob(".*tmp"))  # no temp files left behind


def test_mismatched_description_is_named(tmp_path):
    save_adapters(tmp_path, {"agentview": build_adapter("keypoint", **KW)}, {"kind": "keypoint", "kwargs": KW})
    meta = json.loads((tmp_path / "adapter.json").read_text())
    meta["kwargs"]["hidden_channels"] = 5
    (tmp_path / "adapter.json").write_text(json.dumps(meta))
    with pytest.raises(ValueError, match="agentview"):
        load_adapters(tmp_path)
    with pytest.raises(FileNotFoundError, match="adapter.json"):
        load_adapters(tmp_path / "missing")
    with pytest.raises(ValueError, match="unknown adapter kind"):
        build_adapter("mlp")


def test_written_files_get_the_usual_mode(tmp_path):
    import os

    from gap_rl.atomic import atomic_write_text

    path = atomic_write_text(tmp_path / "x.txt", "hi")
    mask = os.umask(0)
    os.umask(mask)
    assert (path.stat().st_mode & 0o777) == (0o666 & ~mask)

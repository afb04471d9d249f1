"""bench/mask_sizes.py on a small demo file whose masks are known."""

import importlib.util
import json
from pathlib import Path

import pytest

from test_data_hdf5 import ENTITIES, H, W, make_episode, write_demos

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def bench():
    spec = importlib.util.spec_from_file_location("mask_sizes", REPO / "bench" / "mask_sizes.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_it_reports_each_masked_entity_of_the_last_episodes(bench, tmp_path):
    episodes = [make_episode(3, seed) for seed in range(3)]
    for ep in episodes[:2]:
        ep.get(("agentview", "masks"))[:] = False  # the first two: nothing in view
    path = write_demos(tmp_path / "scenes.hdf5", episodes,
                       env_args={"env_name": "Toy", "gap_rl": {"task": "toy", "frames": "resets"}})
    out = tmp_path / "sizes.json"
    assert bench.main([str(path), "--last", "1", "--delta-min", "0.1", "--out", str(out)]) == 0
    report = json.loads(out.read_text())
    assert (report["task"], report["episodes"], report["num_episodes"], report["num_frames"]) == ("toy", "resets", 1, 3)
    rows = report["cameras"]["agentview"]
    assert list(rows) == list(ENTITIES)
    masks = episodes[2].get(("agentview", "masks"))
    for i, name in enumerate(ENTITIES):
        assert rows[name]["visible_fraction"] == 1.0
        assert rows[name]["pixels"] == float(masks[:, i].flatten(1).sum(-1).median())
        assert rows[name]["diameter_over_delta_min"] == pytest.approx(2 * rows[name]["equivalent_radius"] / 0.1)
    assert 0 < rows[ENTITIES[0]]["pixels"] < H * W

    bench.main([str(path), "--last", "3", "--out", str(out)])  # now the empty frames count too
    assert json.loads(out.read_text())["cameras"]["agentview"][ENTITIES[0]]["visible_fraction"] == pytest.approx(1 / 3)
    with pytest.raises(SystemExit, match="--last 4: the file's first 3 episodes"):
        bench.main([str(path), "--last", "4"])

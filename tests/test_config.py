"""The typed run config: unknown keys, types and ranges refused with the dotted key."""

import subprocess
import sys
from pathlib import Path

import pytest

from gap_rl import experiment
from gap_rl.config import ConfigError, ProxyConfig, RunConfig, TrainConfig, read_section

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("raw, message", [
    ({"train": {"stepz": 5}}, "unknown key 'train.stepz'; known: steps, epochs, batch_size"),
    ({"proxy": {"lambda_dvi": 9}}, "unknown key 'proxy.lambda_dvi'; known: task, num_demos"),
    ({"seeed": 1}, "unknown key 'seeed'; known: task, method"),
    ({"train": {"steps": "5"}}, "'train.steps': expected NoneType or int, got str '5'"),
    ({"adapter": {"num_keypoints": True}}, "'adapter.num_keypoints': expected int, got bool True"),
    ({"proxy": {"lambda_div": -1}}, "'proxy.lambda_div': must be >= 0"),
    ({"train": {"ema_decay": 1.0}}, "'train.ema_decay': must be in"),
    ({"num_demos": 60}, "'num_demos': 60 demos asked but data.total_demos is 50"),
    ({"policy": {"horizon": 10, "down_dims": [8, 16, 32]}}, "'policy.horizon': 10 must be divisible by 4"),
    ({"proxy": {"terms": ["centre"]}}, "'proxy.terms'"),
    ({"proxy": {"frames": "reset"}}, "'proxy.frames': expected one of ['demos', 'resets'], got 'reset'"),
    ({"eval": 3}, "'eval': expected a mapping"),
    ({"train": {"steps": 100, "schedule_steps": 50}}, "'train.schedule_steps': needs 'steps' and must be an integer >= it"),
    ({"train": {"steps": None, "epochs": 3, "schedule_steps": 500}}, "'train.schedule_steps': needs 'steps'"),
])
def test_bad_entries_are_refused_with_their_dotted_key(raw, message):
    with pytest.raises(ConfigError, match=message.replace("(", r"\(").replace("[", r"\[")):
        RunConfig.from_dict(raw)
    with pytest.raises(ValueError, match="run config|unknown key"):  # the grid's validation says the same
        experiment.validate_run(raw)


def test_weights_that_name_no_file_are_refused_with_the_accepted_values(tmp_path):
    with pytest.raises(ValueError, match="'weights': 'random' is neither 'pretrained', null"):
        experiment.validate_run({"weights": "random"})
    ckpt = tmp_path / "r18.pth"
    ckpt.write_bytes(b"x")
    experiment.validate_run({"weights": str(ckpt), "backbone": "resnet18", "method": "ss"})  # a file: read later


def test_defaults_fill_what_is_not_given_and_ints_are_accepted_as_floats():
    cfg = RunConfig.from_dict({"proxy": {"lambda_div": 3}, "train": {"steps": 7}})
    assert cfg.proxy.lambda_div == 3.0 and isinstance(cfg.proxy.lambda_div, float)
    assert cfg.train.steps == 7 and cfg.train.batch_size == 64 and cfg.proxy.delta_min == 0.15
    d = cfg.to_dict()
    assert d["adapter"]["num_keypoints"] == 16 and d["eval"]["seed"] == 100_000
    assert RunConfig.from_dict(d) == cfg  # a filled config reads back as itself


def test_gap_loss_settings_from_a_grid_file_reach_pretraining(monkeypatch, tmp_path):
    seen = {}

    def fake_pretrain(episodes, entities, out, proxy, adapter, *, backbone_meta, cameras, device=None, data=None):
        seen.update(vars(proxy), data=data)

    monkeypatch.setattr("gap_rl.loops.pretrain.pretrain_gap", fake_pretrain)
    monkeypatch.setattr("gap_rl.models.backbones.factory.backbone_from_config",
                        lambda c, device=None: type("B", (), {})())
    monkeypatch.setattr(experiment, "demos_with_features", lambda *a, **k: [])
    monkeypatch.setattr(experiment, "mask_entities", lambda path: ["cube", "robot"])
    monkeypatch.setattr(experiment, "select_entities", lambda eps, names, chosen: names)
    monkeypatch.setattr(experiment, "training_demos_record", lambda path, n: {"file": path.name, "num_demos": n})
    monkeypatch.setattr(experiment, "backbone_meta", lambda *a: {}, raising=False)
    monkeypatch.setattr("gap_rl.models.backbones.factory.backbone_meta", lambda *a: {})
    cfg = {"task": "can", "method": "gap", "backbone": "resnet18", "num_demos": 2,
           "proxy": {"lambda_center": 1.5, "lambda_spread": 0.25, "lambda_div": 4, "delta_min": 0.1,
                     "spread_scale": 0.6}, "data": {"total_demos": 2}}
    art = experiment.shared_artifacts(cfg)[-1]
    assert art.kind == "gap_adapter"
    other = experiment.shared_artifacts({**cfg, "proxy": {**cfg["proxy"], "lambda_div": 2}})[-1]
    assert other.key != art.key  # another loss weight is another adapter
    experiment._pretrain_gap_artifact(art.config, tmp_path / "demos.hdf5", tmp_path / "out", tmp_path)
    assert (seen["lambda_center"], seen["lambda_spread"], seen["lambda_div"], seen["delta_min"],
            seen["spread_scale"]) == (1.5, 0.25, 4.0, 0.1, 0.6)
    assert seen["data"] == {"file": "demos.hdf5", "num_demos": 0}  # the proxy file, recorded with the adapter


def test_a_typo_in_a_grid_file_stops_the_grid_before_anything_runs(tmp_path):
    grid = tmp_path / "typo.yaml"
    grid.write_text("name: typo\nextends: [base]\nbase:\n  train: {stepz: 5}\naxes:\n  method: [ss, gap]\n")
    out = subprocess.run([sys.executable, str(ROOT / "bench" / "run.py"), "--grid", str(grid), "--dry-run"],
                         capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert out.returncode != 0
    assert "unknown key 'train.stepz'" in out.stdout + out.stderr


def test_one_section_reads_as_the_whole_config_does_and_resolves_its_budget():
    assert read_section(ProxyConfig, {"steps": 5}, "proxy") == ProxyConfig(steps=5)
    with pytest.raises(ConfigError, match="unknown key 'proxy.stepz'"):
        read_section(ProxyConfig, {"stepz": 5}, "proxy")
    train = TrainConfig(steps=None, epochs=3, batch_size=64, snapshot_at=[400, 100, 900])
    assert train.resolve_steps(frames=1000) == 3 * 16  # 1000 frames at batch 64: 16 batches an epoch
    assert TrainConfig(steps=700).resolve_steps(frames=1) == 700
    assert train.snapshots(500) == [100, 400]  # in order, those before the end only
    with pytest.raises(ConfigError, match="'train.warmup_steps': must be >= 0"):
        RunConfig.from_dict({"train": {"warmup_steps": -1}})
    with pytest.raises(ConfigError, match=r"'train.snapshot_at': \[100, 200\] not before the run's end \(train.steps 100\)"):
        RunConfig.from_dict({"train": {"steps": 100, "snapshot_at": [50, 100, 200]}})



def test_reset_scenes_are_a_proxy_file_of_their_own_and_leave_the_demo_keys_as_they_were():
    cfg = {"task": "stack_cube_ee", "method": "gap", "backbone": "efficientnet_lite0", "num_demos": 100,
           "data": {"total_demos": 100}, "proxy": {"task": "stack_cube_ee", "entities": ["cubeA", "cubeB"]}}
    target, demos, adapter = experiment.shared_artifacts(cfg)
    # the key of the 100 StackCube demos on the grids' shared folders: adding frame sources must not move it
    assert target.key == demos.key == "demos-7fae7200ef3e" and "source" not in demos.config
    scenes_cfg = {**cfg, "proxy": {**cfg["proxy"], "frames": "resets", "num_demos": 2000}}
    experiment.validate_run(scenes_cfg)
    target2, scenes, adapter2 = experiment.shared_artifacts(scenes_cfg)
    assert target2.key == target.key and scenes.config["source"] == "resets" and scenes.config["num_demos"] == 2000
    assert scenes.key != experiment.shared_artifacts({**scenes_cfg, "proxy": {**scenes_cfg["proxy"],
                                                                              "frames": "demos"}})[1].key
    assert adapter2.depends == (scenes.key,) and adapter2.key != adapter.key
    with pytest.raises(ValueError, match="'proxy.frames': 'resets' frames carry no expert actions"):
        experiment.validate_run({**scenes_cfg, "method": "policy_pretrain"})


def test_the_cover_term_is_opt_in_and_leaves_the_adapters_built_before_it_their_keys():
    from gap_rl.grid.spec import load_grid

    default = load_grid("default").runs
    gap = next(r.config for r in default if r.config["method"] == "gap")
    adapter = experiment.shared_artifacts(gap)[-1]
    # the Lift adapter of the shipped grids' results (docs/results/square/probe/probe_n30.json names it)
    assert adapter.key == "gap_adapter-1c78cbc57c08" and "lambda_cover" not in adapter.config["proxy"]
    assert RunConfig.from_dict({}).proxy.terms == ["center", "spread", "div"]
    cover = {**gap, "proxy": {**gap["proxy"], "terms": ["center", "spread", "div", "cover"]}}
    experiment.validate_run(cover)
    heavier = {**cover, "proxy": {**cover["proxy"], "lambda_cover": 3}}
    keys = {a.key for a in (adapter, experiment.shared_artifacts(cover)[-1], experiment.shared_artifacts(heavier)[-1])}
    assert len(keys) == 3
    with pytest.raises(ConfigError, match="'proxy.lambda_cover': must be >= 0"):
        RunConfig.from_dict({"proxy": {"lambda_cover": -1}})

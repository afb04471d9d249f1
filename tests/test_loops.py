import pytest
import torch

from gap_rl.data.feature_cache import cached_features
from gap_rl.data.synthetic import ENTITIES, synthetic_episodes
from gap_rl.config import AdapterConfig, EvalConfig, ProxyConfig, TrainConfig
from gap_rl.loops.evaluate import evaluate_policy
from gap_rl.loops.pretrain import pretrain_gap
from gap_rl.loops.train_policy import train_policy
from gap_rl.methods import build_policy
from gap_rl.models.adapters.io import load_adapters
from gap_rl.models.backbones.factory import backbone_from_config

from _dummy_env import TwoCameraEnv

pytestmark = pytest.mark.usefixtures("quiet_random_init")
CAMS = ("agentview", "wrist")
TINY = {"name": "resnet18", "input_size": 32, "stages": 1, "init_seed": 0}  # 64 x 8 x 8 at 32 px


def test_random_init_backbone_is_repeatable_and_recorded():
    a, b = backbone_from_config(TINY), backbone_from_config(TINY)
    c = backbone_from_config({**TINY, "init_seed": 1})
    assert torch.equal(a.trunk[0].weight, b.trunk[0].weight)
    assert not torch.equal(a.trunk[0].weight, c.trunk[0].weight)
    assert a.provenance["pretrained"] is False and a.provenance["init_seed"] == 0


def test_feature_cache_computes_once_and_invalidates(tmp_path):
    episodes = synthetic_episodes(2, 5, size=32)
    backbone = backbone_from_config(TINY)
    calls = []
    backbone.register_forward_hook(lambda *a: calls.append(1))
    dataset = {"path": "synthetic", "demos": [0, 1]}
    first, folder = cached_features(episodes, backbone, CAMS, tmp_path, dataset)
    n_calls = len(calls)
    again, folder2 = cached_features(episodes, backbone, CAMS, tmp_path, dataset)
    assert n_calls > 0 and len(calls) == n_calls and folder2 == folder
    assert first[1]["wrist", "features"].dtype == torch.float16
    expected = backbone(episodes[1]["wrist", "pixels"].permute(0, 3, 1, 2).float() / 255)
    assert torch.allclose(again[1]["wrist", "features"].float(), expected, atol=1e-2, rtol=1e-2)
    assert ("wrist", "pixels") not in again[0].keys(True)
    other, folder3 = cached_features(episodes, backbone_from_config({**TINY, "init_seed": 1}), CAMS, tmp_path, dataset)
    assert folder3 != folder
    _, folder4 = cached_features(episodes, backbone, CAMS, tmp_path, {**dataset, "demos": [0, 2]})
    assert folder4 != folder


def _features(episodes, tmp_path, cfg=None):
    backbone = backbone_from_config(cfg or TINY)
    with_feats, _ = cached_features(episodes, backbone, CAMS, tmp_path / "cache", {"path": "synthetic"})
    return with_feats, backbone


@pytest.mark.slow
def test_gap_pretraining_loop_moves_keypoints_onto_masks(tmp_path):
    episodes = synthetic_episodes(5, 40, size=64)
    with_feats, backbone = _features(episodes, tmp_path, {**TINY, "input_size": 64})
    proxy = ProxyConfig(steps=250, batch_size=32, lr=3e-3)
    adapter = AdapterConfig(num_keypoints=8, hidden_channels=128)
    summary = pretrain_gap(with_feats, ENTITIES, tmp_path / "gap", proxy, adapter, checkpoint_every=100,
                           backbone_meta={"provenance": backbone.provenance})
    for cam in CAMS:
        for name in ENTITIES:
            before = summary["keypoints_before"][cam][name]["on_mask"]
            after = summary["keypoints_after"][cam][name]["on_mask"]
            assert after > before + 0.3, (cam, name, before, after)
    adapters, meta = load_adapters(tmp_path / "gap" / "adapter")
    assert set(adapters) == set(CAMS) and meta["entities"]["wrist"] == list(ENTITIES)
    assert meta["backbone"]["provenance"]["pretrained"] is False


def test_gap_holds_out_enough_one_frame_scenes_for_its_keypoint_report(tmp_path):
    demos, backbone = _features(synthetic_episodes(2, 40, size=32), tmp_path)
    scenes = [ep[t:t + 1] for ep in demos for t in range(len(ep))]  # 80 one-frame episodes
    proxy, adapter = ProxyConfig(steps=2, batch_size=8), AdapterConfig(num_keypoints=4, hidden_channels=8)
    meta = {"provenance": backbone.provenance}
    held = {name: pretrain_gap(eps, ENTITIES, tmp_path / name, proxy, adapter, backbone_meta=meta)["config"]
            ["holdout_episodes"] for name, eps in (("demos", demos), ("scenes", scenes), ("few", scenes[:20]))}
    assert held == {"demos": 1, "scenes": 32, "few": 10}  # never more than half the episodes
    with pytest.raises(ValueError, match="need more than 1 proxy episodes, got 1"):
        pretrain_gap(scenes[:1], ENTITIES, tmp_path / "one", proxy, adapter, backbone_meta=meta)


def _tiny_policy(seed=0, method="ss", pretrained_adapters=None):
    torch.manual_seed(seed)
    return build_policy(method, cameras=CAMS, channels=64, proprio_dim=9, action_dim=7,
                        adapter_cfg={"num_keypoints": 4, "hidden_channels": 8},
                        policy_cfg={"down_dims": (16, 32), "step_embed_dim": 16},
                        pretrained_adapters=pretrained_adapters)


@pytest.mark.parametrize("method, adapter_trains", [("gap_frozen", False), ("gap", True)])
def test_a_frozen_gap_adapter_keeps_its_pre_trained_weights_while_the_head_learns(method, adapter_trains, tmp_path):
    from gap_rl.models.adapters.io import build_adapter

    episodes, _ = _features(synthetic_episodes(2, 20, size=32), tmp_path)
    torch.manual_seed(7)
    pre_trained = {c: build_adapter("keypoint", in_channels=64, num_keypoints=4, hidden_channels=8) for c in CAMS}
    policy = _tiny_policy(method=method, pretrained_adapters=pre_trained)
    head_before = {k: v.clone() for k, v in policy.unet.state_dict().items()}
    cfg = TrainConfig(steps=6, batch_size=8, warmup_steps=0, lr=1e-2, ema_decay=0.5)
    trained = train_policy(episodes, policy, tmp_path / method, cfg)["ema_policy"]
    for cam in CAMS:
        got, start = trained.encoder.poolers[cam].state_dict(), pre_trained[cam].state_dict()
        unchanged = all(torch.equal(got[k], start[k]) for k in start)
        assert unchanged != adapter_trains, (method, cam)
    assert any(not torch.equal(v, head_before[k]) for k, v in trained.unet.state_dict().items())


def test_killed_training_resumes_to_the_same_weights(tmp_path):
    episodes, _ = _features(synthetic_episodes(2, 20, size=32), tmp_path)
    cfg = TrainConfig(steps=12, batch_size=8, checkpoint_every=4, warmup_steps=0)
    unbroken = train_policy(episodes, _tiny_policy(), tmp_path / "a", cfg)
    # "killed" after 6 steps: the checkpoint from step 4 survives, steps 5-6 are lost
    partial = train_policy(episodes, _tiny_policy(), tmp_path / "b", cfg, stop_after=6)
    assert partial["fit"]["finished"] is False and "ema_policy" not in partial
    resumed = train_policy(episodes, _tiny_policy(seed=123), tmp_path / "b", cfg)
    assert resumed["fit"]["steps"] == 12
    a, b = unbroken["ema_policy"].state_dict(), resumed["ema_policy"].state_dict()
    assert a.keys() == b.keys()
    for k in a:
        assert torch.equal(a[k], b[k]), k


def test_a_run_with_a_longer_schedule_is_the_start_of_that_schedule(tmp_path):
    from gap_rl.loops.fit import FitConfig, _cosine_with_warmup

    short = _cosine_with_warmup(FitConfig(steps=12, warmup_steps=2, schedule_steps=48))
    long = _cosine_with_warmup(FitConfig(steps=48, warmup_steps=2))
    annealed = _cosine_with_warmup(FitConfig(steps=12, warmup_steps=2))
    assert [short(t) for t in range(12)] == [long(t) for t in range(12)]
    assert short(11) > 0.9 and annealed(11) < 0.05
    with pytest.raises(ValueError, match="schedule_steps"):
        FitConfig(steps=12, schedule_steps=6)
    episodes, _ = _features(synthetic_episodes(2, 20, size=32), tmp_path)
    cfg = TrainConfig(steps=8, batch_size=8, warmup_steps=0, lr=1e-3, schedule_steps=80)
    summary = train_policy(episodes, _tiny_policy(), tmp_path / "run", cfg)
    assert summary["fit"]["last"]["lr"] > 0.9e-3  # still near the peak: the schedule runs on past step 8


def test_training_logs_when_it_logged_each_step_beside_the_loss(tmp_path):
    """The wall time of each logged step is what ``bench/run.py --dry-run`` reads a run's speed from."""
    import time

    from torchrl.record.loggers.csv import CSVLogger

    from gap_rl.grid.runner import LOSS_LOG, WALL_TIME_LOG, read_scalar_log

    episodes, _ = _features(synthetic_episodes(2, 20, size=32), tmp_path)
    before = time.time()
    train_policy(episodes, _tiny_policy(), tmp_path / "run", TrainConfig(steps=8, batch_size=8, warmup_steps=0),
                 logger=CSVLogger("train", log_dir=str(tmp_path / "run")))
    after = time.time()
    wall_times = read_scalar_log(tmp_path / "run" / WALL_TIME_LOG)
    assert [s for s, _ in wall_times] == [s for s, _ in read_scalar_log(tmp_path / "run" / LOSS_LOG)] == [8]
    assert before <= wall_times[0][1] <= after


def test_time_spent_in_snapshots_is_not_counted_as_training(tmp_path):
    """On the CPU a snapshot's evaluation runs while training waits: the training speed leaves it out."""
    import time

    episodes, _ = _features(synthetic_episodes(2, 20, size=32), tmp_path)
    cfg = TrainConfig(steps=4, batch_size=8, warmup_steps=0, snapshot_at=[2])
    started = time.perf_counter()
    fit = train_policy(episodes, _tiny_policy(), tmp_path / "run", cfg,
                       on_snapshot=lambda step, policy: time.sleep(1.0))["fit"]
    whole_call = time.perf_counter() - started
    assert fit["snapshot_seconds"] >= 1.0
    assert fit["seconds"] <= whole_call - 1.0  # the pause is not training time
    assert fit["steps_per_second"] == pytest.approx(4 / fit["seconds"])


def test_evaluation_counts_success_once_over_seeded_episodes():
    backbone = backbone_from_config(TINY)
    policy = _tiny_policy()
    cfg = EvalConfig(episodes=3, max_episode_steps=10, num_inference_steps=2)
    good = evaluate_policy(TwoCameraEnv(size=32, success_after=4), policy, backbone, cfg)
    assert good["success_rate"] == 1.0 and good["episode_lengths"] == [4, 4, 4]
    assert good["seeds"] == [cfg.seed, cfg.seed + 1, cfg.seed + 2]
    bad = evaluate_policy(TwoCameraEnv(size=32, success_after=50), policy, backbone, cfg)
    assert bad["success_rate"] == 0.0 and bad["episode_lengths"] == [10, 10, 10]

"""Our loss modules inside TorchRL's own Trainer, fed from our replay buffers."""

import itertools

import pytest
import torch
from torchrl.trainers import Trainer

from gap_rl.data import make_sequence_buffer
from gap_rl.data.synthetic import synthetic_episodes
from gap_rl.methods import build_policy
from gap_rl.models.backbones.factory import backbone_from_config
from gap_rl.objectives.diffusion import DiffusionPolicyLoss

CAMS = ("agentview", "wrist")


class BufferBatches:
    """An iterable of replay-buffer samples, what Trainer expects from a collector."""

    init_random_frames = 0

    def __init__(self, buffer, num_batches):
        self.buffer, self.num_batches = buffer, num_batches

    def __iter__(self):
        for _ in range(self.num_batches):
            yield self.buffer.sample()

    def shutdown(self):
        pass


def test_diffusion_loss_trains_under_torchrl_trainer(tmp_path):
    episodes = synthetic_episodes(2, 24, size=32)
    with pytest.warns(UserWarning, match="RANDOMLY"):
        backbones = {cam: backbone_from_config({"name": "resnet18", "input_size": 32, "stages": 1, "frozen": False})
                     for cam in CAMS}
    policy = build_policy("e2e", cameras=CAMS, channels=64, proprio_dim=9, action_dim=7,
                          adapter_cfg={"num_keypoints": 4, "hidden_channels": 8},
                          policy_cfg={"down_dims": (16, 32), "step_embed_dim": 16}, e2e_backbones=backbones)
    policy.action_normalizer.fit(torch.cat([ep["action"] for ep in episodes]))
    policy.proprio_normalizer.fit(torch.cat([ep["observation"] for ep in episodes]))
    buffer = make_sequence_buffer(episodes, keys=[(c, "pixels") for c in CAMS] + ["observation"], batch_size=8, seed=0)
    loss = DiffusionPolicyLoss(policy)
    before = [p.detach().clone() for p in loss.parameters()]
    batches = 6
    trainer = Trainer(
        collector=BufferBatches(buffer, batches), total_frames=batches * 8, frame_skip=1,
        optim_steps_per_batch=1, loss_module=loss, optimizer=torch.optim.Adam(loss.parameters(), lr=1e-3),
        save_trainer_file=None, progress_bar=False,
    )
    trainer.train()
    changed = [not torch.equal(b, a) for b, a in zip(before, loss.parameters())]
    assert all(itertools.islice(changed, 3)) and sum(changed) > len(changed) // 2


def test_gap_loss_trains_the_adapters_under_torchrl_trainer():
    from tensordict.nn import TensorDictModule, TensorDictSequential

    from gap_rl.data import make_frame_buffer
    from gap_rl.models.adapters import KeypointAdapter
    from gap_rl.objectives import GAPLoss

    episodes = synthetic_episodes(2, 12, size=32)
    with pytest.warns(UserWarning, match="RANDOMLY"):
        backbone = backbone_from_config({"name": "resnet18", "input_size": 32, "stages": 1})
    for ep in episodes:
        for cam in CAMS:
            with torch.no_grad():
                ep.set((cam, "features"), backbone(ep.get((cam, "pixels")).movedim(-1, -3).float() / 255))
    adapters = TensorDictSequential(*[
        TensorDictModule(KeypointAdapter(64, 4, 8), in_keys=[(c, "features")], out_keys=[(c, "keypoints")])
        for c in CAMS])
    loss = GAPLoss(adapters, cameras=CAMS)
    buffer = make_frame_buffer(episodes, keys=[(c, k) for c in CAMS for k in ("features", "masks")], batch_size=8,
                               seed=0)
    first = loss(buffer.sample())
    before = sum(v.detach() for k, v in first.items() if k.startswith("loss_"))
    batches = 30
    trainer = Trainer(
        collector=BufferBatches(buffer, batches), total_frames=batches * 8, frame_skip=1,
        optim_steps_per_batch=1, loss_module=loss, optimizer=torch.optim.Adam(loss.parameters(), lr=1e-2),
        save_trainer_file=None, progress_bar=False,
    )
    trainer.train()
    torch.manual_seed(0)
    after = loss(buffer.sample())
    assert set(k for k in after.keys() if k.startswith("loss_")) == {"loss_center", "loss_spread", "loss_div"}
    assert sum(v.detach() for k, v in after.items() if k.startswith("loss_")) < 0.5 * before


def test_diffusion_loss_keys_can_be_renamed():
    policy = build_policy("ss", cameras=CAMS, channels=8, proprio_dim=3, action_dim=2,
                          adapter_cfg={"num_keypoints": 4, "hidden_channels": 4},
                          policy_cfg={"down_dims": (8, 16), "step_embed_dim": 8})
    loss = DiffusionPolicyLoss(policy)
    assert loss.in_keys == [(c, "features") for c in CAMS] + ["observation", "action"]
    loss.set_keys(camera_input="vfm", proprio="proprio", action="expert_action")
    assert loss.in_keys == [(c, "vfm") for c in CAMS] + ["proprio", "expert_action"]
    from tensordict import TensorDict

    batch = TensorDict({**{(c, "vfm"): torch.randn(4, 2, 8, 5, 5) for c in CAMS}, "proprio": torch.randn(4, 2, 3),
                        "expert_action": torch.randn(4, 16, 2)}, batch_size=[4])
    out = loss(batch)
    assert list(out.keys()) == ["loss_diffusion"] and torch.isfinite(out["loss_diffusion"])
    with pytest.raises(KeyError, match="the batch has no .*agentview.*vfm"):
        loss(batch.exclude(("agentview", "vfm")))

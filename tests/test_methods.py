"""The method registry, and policies that rebuild from their own description."""

import pytest
import torch

from gap_rl.methods import METHODS, build_policy, get_method
from gap_rl.models.adapters.io import build_adapter
from gap_rl.models.backbones.factory import backbone_from_config
from gap_rl.policy.io import load_policy, policy_meta, save_policy

CAMS = ("agentview", "wrist")
ADAPTER = {"num_keypoints": 4, "hidden_channels": 8, "out_dim": 12, "num_heads": 2, "pooler": "afa"}
POLICY = {"down_dims": (8, 16), "step_embed_dim": 8}


def _build(name):
    method = get_method(name)
    backbones = pretrained = None
    if method.trains_backbone:
        backbones = {c: backbone_from_config({"name": "resnet18", "input_size": 32, "stages": 1, "frozen": False})
                     for c in CAMS}
    if method.init_from:
        kind = method.pooler_kind(ADAPTER)
        kwargs = {"in_channels": 64, "num_keypoints": 4, "hidden_channels": 8} if kind == "keypoint" else \
            {"in_channels": 64, "num_heads": 2, "out_dim": 12}
        pretrained = {c: build_adapter(kind, **kwargs) for c in CAMS}
    torch.manual_seed(0)
    return build_policy(name, cameras=CAMS, channels=64, proprio_dim=3, action_dim=2, adapter_cfg=ADAPTER,
                        policy_cfg=POLICY, e2e_backbones=backbones, pretrained_adapters=pretrained), backbones


def test_every_method_has_one_record():
    assert set(METHODS) == {"e2e", "ss", "afa", "gap", "gap_frozen", "avgpool", "policy_pretrain"}
    assert [n for n, m in METHODS.items() if m.trains_backbone] == ["e2e"]
    assert [n for n, m in METHODS.items() if not m.trains_pooler] == ["gap_frozen"]
    assert {n: m.init_from for n, m in METHODS.items() if m.init_from} == {
        "gap": "gap_adapter", "gap_frozen": "gap_adapter", "policy_pretrain": "proxy_policy_adapter"}
    assert get_method("policy_pretrain").pooler_kind({"pooler": "afa"}) == "attentive"
    assert get_method("gap").has_keypoints({}) and not get_method("afa").has_keypoints({})
    with pytest.raises(ValueError, match="unknown method 'gapp'"):
        get_method("gapp")


@pytest.mark.parametrize("name", sorted(METHODS))
def test_saved_policy_rebuilds_from_its_description_alone(name, tmp_path, quiet_random_init):
    policy, backbones = _build(name)
    episodes = [{"observation": torch.zeros(2, 3), "action": torch.zeros(2, 2)}]
    backbone_meta = {"name": "resnet18", "kwargs": {"input_size": 32, "stages": 1, "frozen": False},
                     "init_seed": 0, "provenance": {}}
    # a method name the registry does not know: loading must not depend on it
    save_policy(tmp_path / "p", policy, policy_meta(f"renamed-{name}", CAMS, 64, episodes, ADAPTER, POLICY,
                                                    backbone_meta))
    loaded, meta = load_policy(tmp_path / "p")
    assert meta["encoder"]["inputs"] == get_method(name).inputs
    expected = {k: v for k, v in policy.state_dict().items()}
    got = loaded.state_dict()
    assert expected.keys() == got.keys() and all(torch.equal(expected[k], got[k]) for k in expected)

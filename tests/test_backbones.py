"""Real loading code on checkpoints written here in the official key layouts."""

import pytest
import torch

from gap_rl.models.backbones import WeightsUnavailableError, build_backbone
from gap_rl.models.backbones import weights as weights_mod

pytestmark = pytest.mark.usefixtures("quiet_random_init")


def _perturbed(module: torch.nn.Module) -> dict:
    """A state dict that differs from a fresh random init, so loading is observable."""
    return {k: v + 0.01 * torch.randn_like(v) if v.is_floating_point() else v for k, v in module.state_dict().items()}


def test_vc1_loads_mae_checkpoint_dropping_decoder(tmp_path):
    source = build_backbone("vc1", input_size=32)
    encoder = _perturbed(source.vit)
    ckpt = {
        "model": {**encoder, "mask_token": torch.zeros(1, 1, 512), "decoder_embed.weight": torch.zeros(512, 768),
                  "decoder_pos_embed": torch.zeros(1, 197, 512)},
        "epoch": 199,
    }
    path = tmp_path / "vc1_vitb.pth"
    torch.save(ckpt, path)
    loaded = build_backbone("vc1", weights=path, input_size=32)
    assert all(torch.equal(loaded.vit.state_dict()[k], v) for k, v in encoder.items())
    assert loaded.provenance["pretrained"] is True and loaded.provenance["source"] == str(path)
    assert len(loaded.provenance["sha256"]) == 64
    assert loaded(torch.rand(2, 3, 40, 40)).shape == (2, 768, 2, 2)


def test_dinov2_loads_hub_checkpoint_with_518px_position_grid(tmp_path):
    source = build_backbone("dinov2", input_size=28)
    state = _perturbed(source.vit)
    assert state["pos_embed"].shape == (1, 1 + 37 * 37, 384)  # the hub checkpoint's grid
    assert any(k.endswith("ls1.gamma") for k in state)
    path = tmp_path / "dinov2_vits14_pretrain.pth"
    torch.save({**state, "mask_token": torch.zeros(1, 384)}, path)
    loaded = build_backbone("dinov2", weights=path, input_size=28)
    assert all(torch.equal(loaded.vit.state_dict()[k], v) for k, v in state.items())
    assert loaded(torch.rand(1, 3, 28, 28)).shape == (1, 384, 2, 2)


def test_r3m_loads_dataparallel_convnet_and_ignores_language_heads(tmp_path):
    reference = build_backbone("r3m_18", input_size=64)
    trunk = _perturbed(reference.trunk)
    # rebuild torchvision names from the trunk's Sequential indices
    tv_names = {"0": "conv1", "1": "bn1", "4": "layer1", "5": "layer2", "6": "layer3", "7": "layer4"}
    tv_state = {}
    for k, v in trunk.items():
        head, rest = k.split(".", 1)
        tv_state[f"{tv_names[head]}.{rest}"] = v
    ckpt = {"r3m": {**{f"module.convnet.{k}": v for k, v in tv_state.items()},
                    "module.lang_enc.weight": torch.zeros(3), "module.lang_rew.0.weight": torch.zeros(2)}}
    path = tmp_path / "r3m_18.pt"
    torch.save(ckpt, path)
    loaded = build_backbone("r3m_18", weights=path, input_size=64)
    assert all(torch.equal(loaded.trunk.state_dict()[k], v) for k, v in trunk.items())
    assert loaded(torch.rand(1, 3, 64, 64)).shape == (1, 512, 2, 2)


def test_r3m_wrong_layout_names_file_and_key(tmp_path):
    path = tmp_path / "not_r3m.pt"
    torch.save({"model": {"x": torch.zeros(1)}}, path)
    with pytest.raises(ValueError, match=r"not_r3m\.pt.*'r3m'"):
        build_backbone("r3m", weights=path)


def test_torchvision_resnet_checkpoint_with_classifier_head(tmp_path):
    import torchvision

    net = torchvision.models.resnet18()
    path = tmp_path / "resnet18.pth"
    torch.save(net.state_dict(), path)
    backbone = build_backbone("resnet18", weights=path, input_size=64, frozen=False)
    assert torch.equal(backbone.trunk[0].weight, net.conv1.weight)
    assert backbone.training is True and all(p.requires_grad for p in backbone.parameters())


def test_checkpoint_that_does_not_fit_lists_missing_keys(tmp_path):
    path = tmp_path / "partial.pth"
    torch.save({"conv1.weight": torch.zeros(64, 3, 7, 7)}, path)
    with pytest.raises(ValueError, match=r"partial\.pth.*missing"):
        build_backbone("resnet18", weights=path)


def test_safetensors_checkpoint(tmp_path):
    from safetensors.torch import save_file

    import torchvision

    net = torchvision.models.resnet18()
    path = tmp_path / "resnet18.safetensors"
    save_file({k: v.contiguous() for k, v in net.state_dict().items()}, str(path))
    backbone = build_backbone("resnet18", weights=path, input_size=32)
    assert torch.equal(backbone.trunk[0].weight, net.conv1.weight)


def test_missing_file_and_offline_pretrained_say_what_to_fetch(tmp_path, monkeypatch):
    with pytest.raises(WeightsUnavailableError, match="nowhere.pth"):
        build_backbone("vc1", weights=tmp_path / "nowhere.pth")

    def offline(url, dest):
        raise OSError("network unreachable")

    monkeypatch.setenv("GAP_RL_WEIGHTS_DIR", str(tmp_path / "weights"))
    monkeypatch.setattr(weights_mod, "_download", offline)
    with pytest.raises(WeightsUnavailableError) as err:
        build_backbone("vc1", weights="pretrained")
    message = str(err.value)
    assert "vc1_vitb.pth" in message and str(tmp_path / "weights") in message
    assert "dl.fbaipublicfiles.com/eai-vc/vc1_vitb.pth" in message


def test_pretrained_is_found_in_weights_dir_without_download(tmp_path, monkeypatch):
    import torchvision

    net = torchvision.models.resnet18()
    (tmp_path / "w").mkdir()
    torch.save(net.state_dict(), tmp_path / "w" / "resnet18-f37072fd.pth")
    monkeypatch.setenv("GAP_RL_WEIGHTS_DIR", str(tmp_path / "w"))
    monkeypatch.setattr(weights_mod, "_download", lambda *a: pytest.fail("must not download"))
    backbone = build_backbone("resnet18", weights="pretrained", input_size=32)
    assert backbone.provenance["url"].startswith("https://download.pytorch.org/")
    assert torch.equal(backbone.trunk[0].weight, net.conv1.weight)


def test_weights_only_refuses_pickled_objects(tmp_path):
    path = tmp_path / "evil.pth"
    torch.save({"model": torch.nn.Linear(2, 2)}, path)  # a pickled module, not tensors
    with pytest.raises(ValueError, match="weights_only=True"):
        build_backbone("vc1", weights=path)


@pytest.mark.parametrize("legacy_format", [True, False])
def test_an_unreadable_checkpoint_in_the_pre_1_6_format_says_which_torch_reads_it(tmp_path, legacy_format):
    path = tmp_path / "old.pth"
    torch.save({"model": torch.nn.Linear(2, 2)}, path, _use_new_zipfile_serialization=not legacy_format)
    with pytest.raises(ValueError, match=f"could not read checkpoint {path} with weights_only=True") as err:
        build_backbone("vc1", weights=path)
    assert ("pre-1.6 format" in str(err.value)) == legacy_format


def test_random_init_is_loud_and_recorded():
    with pytest.warns(UserWarning, match="RANDOMLY INITIALISED"):
        backbone = build_backbone("r3m_18", weights=None, input_size=32)
    assert backbone.provenance == {"backbone": "r3m_18", "pretrained": False, "source": "random-init"}


def test_frozen_backbone_stays_in_eval_without_grads():
    backbone = build_backbone("resnet18", input_size=32, stages=3)
    backbone.train()
    assert backbone.training is False
    assert not any(p.requires_grad for p in backbone.parameters())


@pytest.mark.parametrize(
    "name,kwargs,shape",
    [("vc1", {}, (768, 14, 14)), ("dinov2", {}, (384, 16, 16)), ("r3m", {}, (2048, 7, 7)),
     ("resnet50", {"norm": "group"}, (2048, 7, 7)), ("resnet18", {"stages": 3, "input_size": 84}, (256, 6, 6))],
)
def test_feature_map_shapes_at_default_sizes(name, kwargs, shape):
    assert build_backbone(name, **kwargs).output_shape(84, 84) == shape


def test_bad_names_and_sizes():
    with pytest.raises(ValueError, match="unknown backbone 'clip'"):
        build_backbone("clip")
    with pytest.raises(ValueError, match="multiple of the patch size 14"):
        build_backbone("dinov2", input_size=100)
    with pytest.raises(TypeError, match="float images"):
        build_backbone("resnet18", input_size=32)(torch.zeros(1, 3, 32, 32, dtype=torch.uint8))


def test_group_norm_replaces_every_batchnorm_and_keeps_the_activations_fused_with_them(quiet_random_init):
    """timm's Lite0 fuses ReLU6 into its BatchNorms (``BatchNormAct2d``): the swap must keep them."""
    batch = build_backbone("efficientnet_lite0", input_size=32)
    group = build_backbone("efficientnet_lite0", input_size=32, norm="group")

    def count(net, kind):
        return sum(isinstance(m, kind) for m in net.modules())

    assert count(group, torch.nn.BatchNorm2d) == 0
    assert count(group, torch.nn.GroupNorm) == count(batch, torch.nn.BatchNorm2d) == 33
    assert count(group, torch.nn.ReLU6) == count(batch, torch.nn.ReLU6) > 0
    # 24- and 40-channel layers get 8 groups, the others 16
    assert {m.num_groups for m in group.modules() if isinstance(m, torch.nn.GroupNorm)} == {8, 16}
    stem = group.trunk[:2]  # conv_stem, then its norm and ReLU6
    out = stem(torch.randn(2, 3, 32, 32) * 10)
    assert out.min() >= 0 and out.max() <= 6 and out.max() > 0
    with pytest.raises(ValueError, match="norm must be one of .*'batch'.*got 'layer'"):
        build_backbone("efficientnet_lite0", input_size=32, norm="layer")


@pytest.mark.parametrize("name,kwargs,norm", [
    ("resnet18", {"input_size": 32, "stages": 1}, "group"),
    ("efficientnet_lite0", {"input_size": 32, "out_stride": 8}, "group"),
    ("dinov2", {"input_size": 28}, None),  # a ViT: LayerNorm only, nothing to swap
])
def test_every_backbone_family_trains_end_to_end(name, kwargs, norm, quiet_random_init):
    from gap_rl.models.backbones.factory import backbone_from_config, backbone_from_meta, backbone_meta, \
        trainable_settings

    cfg = trainable_settings({"name": name, "weights": None, **kwargs})
    assert cfg["frozen"] is False and cfg.get("norm") == norm
    net = backbone_from_config(cfg).train()
    assert net.training and not any(isinstance(m, torch.nn.BatchNorm2d) for m in net.modules())
    net(torch.rand(2, 3, 32, 32)).square().mean().backward()
    assert all(p.grad is not None for p in net.parameters() if p.requires_grad)
    # evaluation rebuilds it from what the policy records
    rebuilt = backbone_from_meta(backbone_meta(cfg, net))
    rebuilt.load_state_dict(net.state_dict())


def test_a_setting_the_backbone_does_not_take_is_refused_before_any_run(quiet_random_init):
    from gap_rl.experiment import validate_run
    from gap_rl.models.backbones.factory import backbone_settings

    with pytest.raises(ValueError, match=r"run config 'backbone_kwargs': backbone 'efficientnet_lite0' has no "
                                         r"setting 'out_strid'; its settings: \['input_size', 'out_stride'"):
        validate_run({"task": "can", "method": "ss", "backbone": "efficientnet_lite0",
                      "backbone_kwargs": {"out_strid": 16}})
    with pytest.raises(ValueError, match="backbone 'dinov2' has no setting 'stages'"):  # a ResNet's setting
        backbone_settings("dinov2", None, kwargs={"stages": 3})
    assert backbone_settings("resnet18", None, kwargs={"stages": 3})["stages"] == 3


def test_fetch_weights_finds_or_refuses_the_checkpoint_without_building_the_network(tmp_path, monkeypatch):
    from gap_rl.models.backbones import ResNetBackbone, ViTBackbone, fetch_weights

    def offline(url, dest):
        raise OSError("network unreachable")

    def no_build(*args, **kwargs):
        pytest.fail("fetch_weights must not build the network")

    monkeypatch.setenv("GAP_RL_WEIGHTS_DIR", str(tmp_path / "w"))
    monkeypatch.setattr(weights_mod, "_download", offline)
    monkeypatch.setattr(ViTBackbone, "__init__", no_build)
    monkeypatch.setattr(ResNetBackbone, "__init__", no_build)
    with pytest.raises(WeightsUnavailableError, match=r"pretrained weights for 'vc1_vitb' are not available offline: "
                                                      r".*vc1_vitb.pth does not exist"):
        fetch_weights("vc1", "pretrained")
    (tmp_path / "w").mkdir()
    (tmp_path / "w" / "resnet18-f37072fd.pth").write_bytes(b"not read here")
    assert fetch_weights("resnet18", "pretrained") == tmp_path / "w" / "resnet18-f37072fd.pth"
    assert fetch_weights("r3m", None) is None
    with pytest.raises(WeightsUnavailableError, match="nowhere.pth for backbone 'dinov2_vits14' does not exist"):
        fetch_weights("dinov2", tmp_path / "nowhere.pth")
    assert fetch_weights("efficientnet_lite0", "pretrained").is_file()  # the wheel's file


def test_a_grid_fetches_each_pretrained_backbone_once(monkeypatch):
    import gap_rl.models.backbones as backbones
    from gap_rl.experiment import fetch_weights

    asked = []
    monkeypatch.setattr(backbones, "fetch_weights", lambda name, weights: asked.append((name, weights)))
    fetch_weights([{"task": "can", "method": m, "backbone": b, "weights": w}
                   for m in ("gap", "ss") for b, w in (("vc1", "pretrained"), ("resnet18", None))])
    assert sorted(asked, key=str) == [("resnet18", None), ("vc1", "pretrained")]


@pytest.mark.parametrize("name,kwargs,expected", [
    ("dinov2", {"input_size": 100}, "dinov2_vits14: input_size 100 is not a multiple of the patch size 14"),
    ("efficientnet_lite0", {"out_stride": 7}, r"efficientnet_lite0: out_stride must be one of \[8, 16, 32\], got 7"),
    ("resnet18", {"stages": 5}, "resnet18: stages must be 1..4, got 5"),
    ("resnet50", {"norm": "layer"}, "norm must be one of .*got 'layer'"),
    ("r3m", {"input_size": 0}, "r3m_50: input_size must be a positive integer, got 0"),
])
def test_a_setting_value_the_backbone_cannot_build_with_is_refused_when_planned(name, kwargs, expected):
    from gap_rl.experiment import validate_run

    with pytest.raises(ValueError, match=expected):  # the constructor's own check
        build_backbone(name, **kwargs)
    with pytest.raises(ValueError, match=f"run config 'backbone_kwargs': {expected}"):
        validate_run({"task": "can", "method": "ss", "backbone": name, "backbone_kwargs": kwargs})

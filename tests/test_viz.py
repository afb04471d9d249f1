import json
import warnings

import numpy as np
import pytest
import torch
from tensordict import TensorDict

from gap_rl.viz import (
    PALETTE,
    KeypointPredictor,
    clip_from_demo,
    clip_from_tensordict,
    count_frames,
    draw_camera,
    keypoints_to_canvas,
    render_frame,
    rollout_env,
    save_png,
    save_video,
)
from gap_rl.viz.cli import main

CAMS = ("agentview", "wrist")
ENTITIES = ["robot", "cube"]
SIZE = 32
STEPS = 6


def centre(i: int, n: int) -> float:
    return (2 * i + 1) / n - 1


# ----------------------------------------------------------------------------- overlays

def test_markers_carry_group_colour_at_keypoint_pixels():
    frame = np.zeros((8, 8, 3), dtype=np.uint8)
    # K=4, M=2: keypoints 0,1 -> group 0, keypoints 2,3 -> group 1; each on a pixel centre
    cells = [(1, 1), (6, 2), (2, 6), (5, 5)]  # (col, row)
    kp = torch.tensor([[centre(c, 8), centre(r, 8)] for c, r in cells])
    out = draw_camera(frame, kp, num_groups=2, scale=4, mask_style="none")
    assert out.shape == (32, 32, 3) and out.dtype == np.uint8
    for k, (c, r) in enumerate(cells):
        # the source pixel (r, c) is the 4x4 block [4r:4r+4, 4c:4c+4]; its centre 2x2 is the disc's core
        block = out[4 * r + 1: 4 * r + 3, 4 * c + 1: 4 * c + 3]
        assert (block == np.array(PALETTE[k // 2])).all(), k
    assert (out[16, 16] == 0).all()  # untouched background


def test_markers_are_centred_on_sub_pixel_positions():
    frame = np.zeros((21, 21, 3), dtype=np.uint8)
    kp = torch.tensor([[0.137, -0.291]])
    out = draw_camera(frame, kp, num_groups=1, scale=4, mask_style="none", radius=5)
    ys, xs = np.nonzero((out == np.array(PALETTE[0])).all(-1))
    expected = keypoints_to_canvas(kp, 21, 21, 4)[0]
    # the fully-coloured core is symmetric around the exact position
    assert abs(xs.mean() - expected[0]) < 0.35 and abs(ys.mean() - expected[1]) < 0.35


def test_mask_outline_and_tint_use_entity_colour():
    frame = np.full((8, 8, 3), 100, dtype=np.uint8)
    masks = np.zeros((2, 8, 8), dtype=bool)
    masks[1, 2:6, 2:6] = True
    outlined = draw_camera(frame, None, num_groups=2, masks=masks, scale=4, mask_style="outline")
    assert (outlined[8, 12] == np.array(PALETTE[1])).all()  # top edge of the square
    assert (outlined[16, 16] == 100).all()  # inside untouched
    tinted = draw_camera(frame, None, num_groups=2, masks=masks, scale=4, mask_style="tint", tint_alpha=0.5)
    expected = np.round((100 + np.array(PALETTE[1])) / 2)
    assert np.abs(tinted[16, 16].astype(int) - expected).max() <= 1
    assert (tinted[0, 0] == 100).all()
    with pytest.raises(ValueError, match="num_groups"):
        draw_camera(frame, None, num_groups=3, masks=masks)


def test_render_frame_places_cameras_side_by_side_with_labels():
    frames = {cam: np.zeros((SIZE, SIZE, 3), dtype=np.uint8) for cam in CAMS}
    kp = {cam: torch.zeros(4, 2) for cam in CAMS}
    masks = {cam: torch.zeros(2, SIZE, SIZE, dtype=torch.bool) for cam in CAMS}
    image = render_frame(frames, kp, masks_by_cam=masks, entities_by_cam={c: ENTITIES for c in CAMS}, scale=4)
    assert image.shape[1] == 2 * SIZE * 4 + 4 and image.shape[0] > SIZE * 4  # legend strip below
    with pytest.raises(ValueError, match="wrist"):
        render_frame(frames, kp, masks_by_cam=masks, entities_by_cam={"wrist": ["robot"]})


@pytest.mark.parametrize("suffix", [".mp4", ".gif"])
def test_video_round_trip_keeps_frame_count(tmp_path, suffix):
    rng = np.random.default_rng(0)
    frames = [rng.integers(0, 256, (36, 50, 3), dtype=np.uint8) for _ in range(7)]
    path = tmp_path / f"clip{suffix}"
    assert save_video(path, iter(frames), fps=5) == 7
    assert count_frames(path) == 7
    png = save_png(tmp_path / "one.png", frames[0])
    import imageio.v2 as imageio

    assert (imageio.imread(png) == frames[0]).all()
    with pytest.raises(ValueError, match="avi"):
        save_video(tmp_path / "clip.avi", frames)


# ----------------------------------------------------------------------------- sources

def test_clip_from_rollout_appends_last_next_frame_and_zero_actions():
    from _dummy_env import TwoCameraEnv

    env = TwoCameraEnv(size=16)
    td = rollout_env(env, 4, actions="zero", seed=0)
    assert (td["action"] == 0).all()
    clip = clip_from_tensordict(td)
    assert clip.cameras == list(CAMS) and len(clip) == 5
    assert torch.equal(clip.pixels["wrist"][-1], td["next", "wrist", "pixels"][-1])
    assert clip_from_tensordict(rollout_env(env, 3, seed=1), include_last=False).pixels["agentview"].shape[0] == 3


def test_clip_from_tensordict_names_missing_keys():
    td = TensorDict({"agentview": {"pixels": torch.zeros(2, 4, 4, 3, dtype=torch.uint8)}}, batch_size=[2])
    with pytest.raises(KeyError, match="wrist"):
        clip_from_tensordict(td, cameras=["wrist"])


# ----------------------------------------------------------------------------- end to end

def _episode(seed: int) -> TensorDict:
    g = torch.Generator().manual_seed(seed)
    data = {}
    for cam in CAMS:
        masks = torch.zeros(STEPS, 2, SIZE, SIZE, dtype=torch.bool)
        masks[:, 0, 20:, :] = True  # "robot" along the bottom
        for t in range(STEPS):
            masks[t, 1, 6:12, 4 + t: 10 + t] = True  # a "cube" sliding right
        data[cam] = {"pixels": torch.randint(0, 256, (STEPS, SIZE, SIZE, 3), dtype=torch.uint8, generator=g),
                     "masks": masks}
    data["observation"] = torch.zeros(STEPS, 9)
    data["action"] = torch.zeros(STEPS, 7)
    return TensorDict(data, batch_size=[STEPS])


@pytest.fixture(scope="module")
def demo_file(tmp_path_factory):
    from gap_rl.data import DemoWriter

    path = tmp_path_factory.mktemp("demos") / "tiny.hdf5"
    with DemoWriter(path, {"task": "synthetic"}, entities=ENTITIES) as writer:
        writer.append(_episode(0))
        writer.append(_episode(1))
    return path


@pytest.fixture(scope="module")
def adapter_dir(tmp_path_factory):
    from gap_rl.models.adapters.io import build_adapter, save_adapters
    from gap_rl.models.backbones import build_backbone

    kwargs = {"stages": 1, "input_size": SIZE}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # random-init backbone: loud on purpose
        backbone = build_backbone("resnet18", weights=None, **kwargs)
    adapter_kwargs = {"in_channels": backbone.out_channels, "num_keypoints": 4, "hidden_channels": 8,
                      "temperature": 0.1}
    folder = tmp_path_factory.mktemp("ckpt") / "adapter"
    save_adapters(folder, {cam: build_adapter("keypoint", **adapter_kwargs) for cam in CAMS}, {
        "kind": "keypoint", "kwargs": adapter_kwargs, "entities": {cam: ENTITIES for cam in CAMS},
        "backbone": {"name": "resnet18", "kwargs": kwargs, "provenance": backbone.provenance},
    })
    return folder


@pytest.mark.usefixtures("quiet_random_init")
def test_predictor_from_checkpoint_is_chunk_invariant(adapter_dir, demo_file):
    clip = clip_from_demo(demo_file, 1)
    assert clip.entities == {cam: ENTITIES for cam in CAMS} and clip.masks["wrist"].shape == (STEPS, 2, SIZE, SIZE)
    # a random-init backbone is drawn anew on every build: seed both to compare chunking
    torch.manual_seed(3)
    small = KeypointPredictor.from_checkpoint(adapter_dir, chunk_size=2)
    torch.manual_seed(3)
    big = KeypointPredictor.from_checkpoint(adapter_dir, weights=None, chunk_size=64)
    a = small.predict(clip.pixels["agentview"], "agentview")
    b = big(clip.pixels["agentview"].numpy(), "agentview")
    assert a.shape == (STEPS, 4, 2) and torch.allclose(a, b, atol=1e-5)
    assert a.abs().max() <= 1 and not small.is_random
    with pytest.raises(KeyError, match="top_camera"):
        small.predict(clip.pixels["agentview"], "top_camera")
    with pytest.raises(ValueError, match="uint8"):
        small.predict(clip.pixels["agentview"].float(), "agentview")


@pytest.mark.usefixtures("quiet_random_init")
def test_cli_demo_frame_and_metrics(tmp_path, demo_file, adapter_dir, capsys):
    out = tmp_path / "demo1.mp4"
    report = tmp_path / "report.json"
    rc = main(["demo", "--data", str(demo_file), "--adapter", str(adapter_dir), "--demo", "1",
               "--out", str(out), "--report", str(report), "--quiet", "--device", "cpu"])
    assert rc == 0
    assert count_frames(out) == STEPS
    payload = json.loads(report.read_text())
    assert set(payload["cameras"]) == set(CAMS)
    assert set(payload["cameras"]["wrist"]["entities"]) == set(ENTITIES)
    assert payload["cameras"]["agentview"]["entities"]["cube"]["num_pairs"] == STEPS - 1

    png = tmp_path / "frame.png"
    assert main(["frame", "--data", str(demo_file), "--adapter", str(adapter_dir), "--step", "3",
                 "--out", str(png), "--quiet", "--scale", "2"]) == 0
    import imageio.v2 as imageio

    assert imageio.imread(png).shape[1] == 2 * SIZE * 2 + 4

    metrics = tmp_path / "metrics.json"
    assert main(["metrics", "--data", str(demo_file), "--adapter", str(adapter_dir), "--out", str(metrics),
                 "--quiet"]) == 0
    cam = json.loads(metrics.read_text())["cameras"]["agentview"]
    assert cam["num_samples"] == 2 * STEPS and cam["entities"]["cube"]["num_pairs"] == 2 * (STEPS - 1)


@pytest.mark.usefixtures("quiet_random_init")
def test_cli_random_adapter_is_announced_and_video_source(tmp_path, demo_file, adapter_dir, capsys):
    gif = tmp_path / "random.gif"
    with pytest.warns(UserWarning, match="RANDOM ADAPTER"):
        rc = main(["demo", "--data", str(demo_file), "--random-adapter", "--backbone-kwargs",
                   json.dumps({"stages": 1, "input_size": SIZE}), "--max-steps", "3", "--out", str(gif), "--quiet"])
    assert rc == 0 and count_frames(gif) == 3
    assert "RANDOMLY INITIALISED" in capsys.readouterr().err

    video = tmp_path / "in.mp4"
    rng = np.random.default_rng(0)
    save_video(video, [rng.integers(0, 256, (48, 64, 3), dtype=np.uint8) for _ in range(5)], fps=5)
    out = tmp_path / "zero_shot.mp4"
    assert main(["video", "--input", str(video), "--adapter", str(adapter_dir), "--camera", "wrist",
                 "--size", "32", "--stride", "2", "--out", str(out), "--quiet"]) == 0
    assert count_frames(out) == 3


def test_cli_errors_name_files_and_keys(tmp_path, demo_file, adapter_dir, capsys):
    missing = tmp_path / "nope.hdf5"
    assert main(["demo", "--data", str(missing), "--adapter", str(adapter_dir), "--out", str(tmp_path / "x.mp4")]) == 2
    assert str(missing) in capsys.readouterr().err
    assert main(["demo", "--data", str(demo_file), "--adapter", str(tmp_path / "no_ckpt"),
                 "--out", str(tmp_path / "x.mp4")]) == 2
    assert "adapter.json" in capsys.readouterr().err
    assert main(["demo", "--data", str(demo_file), "--adapter", str(adapter_dir), "--demo", "7",
                 "--out", str(tmp_path / "x.mp4")]) == 2
    assert "demo index 7" in capsys.readouterr().err
    with pytest.raises(SystemExit):  # argparse: one of --adapter / --random-adapter is required
        main(["demo", "--data", str(demo_file), "--out", str(tmp_path / "x.mp4")])

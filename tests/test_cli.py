"""pretrain -> train -> evaluate through their command lines, on a tiny synthetic proxy."""

import json

import pytest
import torch

from gap_rl import evaluate as evaluate_cli
from gap_rl import pretrain as pretrain_cli
from gap_rl import train as train_cli
from gap_rl.config import PolicyConfig, TrainConfig
from gap_rl.data import DemoWriter
from gap_rl.data.synthetic import ENTITIES, synthetic_episodes
from gap_rl.policy.io import load_policy

pytestmark = pytest.mark.usefixtures("quiet_random_init")
BACKBONE = ["--backbone", "resnet18", "--backbone-kwargs", '{"input_size": 32, "stages": 1}']


def write_demos(path, n=3, length=20, env_args=None):
    episodes = synthetic_episodes(n, length, size=32)
    for ep in episodes:
        ep.set("state", torch.zeros(length, 4, dtype=torch.float64))
        ep.set("reward", torch.zeros(length, 1))
        ep.set("done", torch.zeros(length, 1, dtype=torch.bool))
    with DemoWriter(path, env_args or {"env_name": "synthetic"}, entities=list(ENTITIES)) as writer:
        for ep in episodes:
            writer.append(ep)
    return path


@pytest.mark.slow
def test_pretrain_train_evaluate_commands(tmp_path):
    data = write_demos(tmp_path / "synthetic.hdf5")
    cache = ["--cache-dir", str(tmp_path / "cache")]
    assert pretrain_cli.main(["--data", str(data), "--out", str(tmp_path / "gap"), "--steps", "6", "--batch-size", "8",
                              "--num-keypoints", "4", "--hidden", "8", "--delta-min", "0.1", *BACKBONE, *cache]) == 0
    pretraining = json.loads((tmp_path / "gap" / "adapter" / "adapter.json").read_text())["pretraining"]
    assert pretraining["data"]["file"] == "synthetic.hdf5" and pretraining["data"]["num_demos"] == 3
    assert pretraining["data"]["task"] is None  # the file does not say, so neither does the record
    assert pretraining["config"]["proxy"]["delta_min"] == 0.1 and pretraining["config"]["proxy"]["lambda_div"] == 2.0

    assert train_cli.main(["--data", str(data), "--out", str(tmp_path / "pol"), "--num-demos", "2", "--method", "gap",
                           "--adapter", str(tmp_path / "gap" / "adapter"), "--steps", "4", "--batch-size", "4",
                           "--down-dims", "16", "32", *cache]) == 0
    policy, meta = load_policy(tmp_path / "pol" / "policy")
    assert meta["method"] == "gap" and meta["backbone"]["kwargs"] == {"input_size": 32, "stages": 1}
    assert meta["image_size"] == 32  # read off the demo file's frames
    assert policy.action_normalizer.fitted

    out = tmp_path / "eval.json"
    assert evaluate_cli.main(["--policy", str(tmp_path / "pol" / "policy"), "--task", "lift", "--episodes", "1",
                              "--max-episode-steps", "10", "--inference-steps", "2",  # frames: the policy's 32 px
                              "--out", str(out), "--videos", str(tmp_path / "videos"), "--num-videos", "1"]) == 0
    result = json.loads(out.read_text())
    assert result["episodes"] == 1 and result["episode_lengths"] == [10]
    assert result["num_envs"] == 1 and result["device"] in ("cpu", "cuda:0")
    assert result["backbone_provenance"]["pretrained"] is False
    assert len(list((tmp_path / "videos").glob("episode000_*.mp4"))) == 1

    # each result says how it was made: the arguments (defaults too), versions and the host's numerics
    made = {"pretrain": json.loads((tmp_path / "gap" / "command.json").read_text()),
            "train": json.loads((tmp_path / "pol" / "command.json").read_text()), "evaluate": result["command"]}
    assert made["pretrain"]["args"]["delta_min"] == 0.1 and made["pretrain"]["args"]["seed"] == 0
    assert made["train"]["args"]["num_demos"] == 2 and made["train"]["args"]["lr"] == TrainConfig().lr
    assert made["evaluate"]["args"]["inference_steps"] == 2 and made["evaluate"]["args"]["execute"] == PolicyConfig().execute
    for name, record in made.items():
        assert record["program"] == f"gap-{name}"
        assert record["versions"]["torch"] and record["versions"]["torchrl"]
        assert record["host"]["cpu_numerics"]["capability"] in ("DEFAULT", "AVX2")


@pytest.mark.slow
@pytest.mark.parametrize("backbone", [BACKBONE, ["--backbone", "efficientnet_lite0", "--backbone-kwargs",
                                                 '{"input_size": 32, "out_stride": 8}']], ids=["resnet18", "lite0"])
def test_train_end_to_end_method_saves_a_loadable_policy(tmp_path, backbone, quiet_random_init):
    data = write_demos(tmp_path / "synthetic.hdf5", n=2)
    assert train_cli.main(["--data", str(data), "--out", str(tmp_path / "e2e"), "--num-demos", "2", "--method", "e2e",
                           "--steps", "2", "--batch-size", "4", "--num-keypoints", "4", "--hidden", "8",
                           "--down-dims", "16", "32", *backbone]) == 0
    policy, meta = load_policy(tmp_path / "e2e" / "policy")
    assert meta["method"] == "e2e" and meta["backbone"]["kwargs"]["frozen"] is False
    assert meta["backbone"]["kwargs"]["norm"] == "group"
    trained_backbone = policy.encoder.poolers["wrist"].backbone
    assert trained_backbone.training is False and any(p.requires_grad for p in trained_backbone.parameters())


# --------------------------------------------------------------------------- layout

COMMANDS = ["collect", "pretrain", "train", "evaluate", "viz"]


def test_entry_points_name_the_cli_modules():
    import importlib
    from pathlib import Path

    tomllib = pytest.importorskip("tomllib")  # Python 3.11+

    scripts = tomllib.loads((Path(__file__).parents[1] / "pyproject.toml").read_text())["project"]["scripts"]
    assert set(scripts) == {f"gap-{c}" for c in COMMANDS}
    for cmd in COMMANDS:
        module, func = scripts[f"gap-{cmd}"].split(":")
        assert module == f"gap_rl.cli.{cmd}" and callable(getattr(importlib.import_module(module), func))


@pytest.mark.parametrize("cmd", COMMANDS)
def test_python_dash_m_still_runs_each_command(cmd, monkeypatch, capsys):
    import runpy
    import sys
    import warnings

    monkeypatch.setattr(sys, "argv", [cmd, "--help"])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # "found in sys.modules" when re-run as __main__
        with pytest.raises(SystemExit) as ei:
            runpy.run_module(f"gap_rl.{cmd}", run_name="__main__", alter_sys=True)
    assert ei.value.code == 0 and f"gap-{cmd}" in capsys.readouterr().out


@pytest.mark.parametrize("cmd", COMMANDS)
def test_a_commands_help_imports_no_pytorch(cmd):
    """``--help`` and argument errors come back at once: building the parser imports neither
    PyTorch nor TorchRL (their import takes seconds), whatever the config's defaults need."""
    import subprocess
    import sys

    probe = (f"import sys\nfrom gap_rl.cli.{cmd} import main\ntry:\n    main(['--help'])\n"
             "except SystemExit:\n    pass\n"
             "print('LOADED', sorted(m for m in ('torch', 'tensordict', 'torchrl') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True).stdout
    assert f"gap-{cmd}" in out and out.rstrip().endswith("LOADED []"), out[-300:]


@pytest.mark.parametrize("package", ["gap_rl.data", "gap_rl.objectives"])
def test_a_packages_exports_load_from_their_submodules_on_use(package):
    import importlib
    import inspect

    pkg = importlib.import_module(package)
    for name in pkg.__all__:
        value = getattr(pkg, name)
        assert name in dir(pkg)
        if inspect.isclass(value) or inspect.isfunction(value):
            assert value.__module__.startswith(package + "."), (name, value.__module__)
    with pytest.raises(AttributeError, match=f"{package}.*no_such_name"):
        getattr(pkg, "no_such_name")


def test_old_import_paths_still_work():
    import gap_rl.cli.collect
    import gap_rl.collect
    import gap_rl.data.collection
    from gap_rl import cli_common
    from gap_rl.cli import _common
    from gap_rl.data import hdf5, hdf5_reader, hdf5_writer
    from gap_rl.viz import cli as viz_cli

    assert gap_rl.collect.collect is gap_rl.data.collection.collect
    assert gap_rl.collect.CollectReport is gap_rl.data.collection.CollectReport
    assert gap_rl.collect.main is gap_rl.cli.collect.main
    assert cli_common.add_backbone_args is _common.add_backbone_args
    assert viz_cli.main is __import__("gap_rl.cli.viz", fromlist=["main"]).main
    assert hdf5.DemoWriter is hdf5_writer.DemoWriter and hdf5.read_demos is hdf5_reader.read_demos
    assert callable(hdf5._open) and callable(hdf5._read_one) and callable(hdf5._cameras_in)


@pytest.mark.parametrize("cmd", ["pretrain", "train", "evaluate", "viz"])
def test_model_commands_take_a_device_and_refuse_a_bad_one_naming_it(cmd, capsys):
    import importlib

    module = importlib.import_module(f"gap_rl.cli.{cmd}")
    argv = (["env", "--task", "lift", "--random-adapter", "--out", "x.mp4"] if cmd == "viz" else []) + ["--device", "gpu"]
    with pytest.raises(SystemExit) as ei:
        module.main(argv)
    assert ei.value.code == 2
    assert "device 'gpu': expected 'auto', 'cpu', 'cuda' or 'cuda:N'" in capsys.readouterr().err


@pytest.mark.parametrize("cmd, argv, expected", [
    ("pretrain", ["--data", "{tmp}/none.hdf5", "--out", "{tmp}/gap", *BACKBONE], "{tmp}/none.hdf5: no such demo file"),
    ("train", ["--data", "{tmp}/none.hdf5", "--out", "{tmp}/pol", "--num-demos", "3", "--method", "ss", *BACKBONE],
     "{tmp}/none.hdf5: no such demo file"),
    ("evaluate", ["--policy", "{tmp}/pol", "--task", "can"], "policy folder {tmp}/pol has no policy.json"),
    ("evaluate", ["--policy", "{tmp}/pol", "--task", "cann"], "unknown task 'cann'; known tasks: ["),
    ("collect", ["--task", "cann", "--num-demos", "1", "--out", "{tmp}/c.hdf5"], "unknown task 'cann'; known tasks: ["),
    ("viz", ["demo", "--data", "{tmp}/none.hdf5", "--random-adapter", "--out", "{tmp}/x.mp4"],
     "{tmp}/none.hdf5: no such demo file"),
])
def test_a_users_error_is_one_line_naming_what_is_wrong_and_exit_status_2(cmd, argv, expected, tmp_path, capsys):
    import importlib

    module = importlib.import_module(f"gap_rl.cli.{cmd}")
    assert module.main([a.replace("{tmp}", str(tmp_path)) for a in argv]) == 2
    err = capsys.readouterr().err
    assert f"gap-{cmd}: error: {expected.replace('{tmp}', str(tmp_path))}" in err
    assert "Traceback" not in err
    assert not (tmp_path / "c.hdf5").exists()


@pytest.mark.parametrize("cmd", ["pretrain", "train"])
@pytest.mark.parametrize("backbone, expected", [
    (["--backbone", "clip"], "unknown backbone 'clip'; expected one of ["),
    (["--backbone", "efficientnet_lite0", "--backbone-kwargs", '{"stages": 3}'],
     "backbone_kwargs: backbone 'efficientnet_lite0' has no setting 'stages'; its settings: ['input_size'"),
])
def test_a_backbone_the_command_cannot_build_is_the_users_error(cmd, backbone, expected, tmp_path, capsys):
    import importlib

    data = write_demos(tmp_path / "synthetic.hdf5", n=2)
    extra = ["--num-demos", "2", "--method", "ss"] if cmd == "train" else []
    module = importlib.import_module(f"gap_rl.cli.{cmd}")
    assert module.main(["--data", str(data), "--out", str(tmp_path / "out"), *extra, *backbone]) == 2
    err = capsys.readouterr().err
    assert f"gap-{cmd}: error: {expected}" in err and "Traceback" not in err


def test_an_error_that_is_not_the_users_keeps_its_traceback():
    from gap_rl.cli._common import reports_user_errors

    @reports_user_errors("gap-x")
    def broken(argv=None):
        raise RuntimeError("a bug")

    @reports_user_errors("gap-x", also=(IndexError,))
    def out_of_range(argv=None):
        raise IndexError("frame 9")

    with pytest.raises(RuntimeError, match="a bug"):
        broken([])
    assert out_of_range([]) == 2


def test_collect_says_it_runs_no_model(capsys):
    from gap_rl.cli import collect

    with pytest.raises(SystemExit):
        collect.main(["--help"])
    help_text = " ".join(capsys.readouterr().out.split())
    assert "no model runs here and there is no --device" in help_text


def test_image_size_for_a_saved_policy(capsys):
    from gap_rl.config import DataConfig
    from gap_rl.policy.io import image_size_for

    assert image_size_for({"image_size": 128}, None) == 128
    assert image_size_for({}, None) == DataConfig().image_size  # saved before the size was recorded
    assert image_size_for({"image_size": 128}, 128) == 128 and capsys.readouterr().err == ""
    assert image_size_for({"image_size": 128}, 84) == 84
    assert "trained on 128 px frames; running it at 84 px" in capsys.readouterr().err


def test_dataset_info_reads_the_frame_size(tmp_path):
    from gap_rl.data import dataset_info

    assert dataset_info(write_demos(tmp_path / "d.hdf5", n=1, length=4))["image_size"] == 32

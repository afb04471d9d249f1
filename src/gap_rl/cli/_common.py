"""Pieces shared by the commands: backbone and device arguments, and how a user's error is reported."""

from __future__ import annotations

import argparse
import functools
import json
import sys


def add_backbone_args(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("backbone")
    g.add_argument("--backbone", default="vc1", help="vc1 | dinov2 | r3m | resnet50 | resnet18 | ... (default vc1)")
    g.add_argument("--weights", default=None,
                   help="'pretrained' (official file), a checkpoint path, or omit for RANDOM init")
    g.add_argument("--backbone-kwargs", type=json.loads, default={},
                   help='JSON, e.g. \'{"input_size": 84, "stages": 3}\'')
    g.add_argument("--init-seed", type=int, default=0, help="seed of a random-init backbone")
    g.add_argument("--backbone-autocast", choices=["bf16"], default=None,
                   help="encode under bf16 autocast (changes the features: a separate feature-cache entry)")


def backbone_config(args) -> dict:
    from gap_rl.models.backbones.factory import backbone_settings

    return backbone_settings(args.backbone, args.weights, args.init_seed, args.backbone_kwargs,
                             args.backbone_autocast)


def device_arg(value: str) -> str:
    """argparse type of ``--device``: the name checked (not resolved: that happens where it runs)."""
    from gap_rl.devices import DeviceError, check_device_name

    try:
        return check_device_name(value)
    except DeviceError as err:
        raise argparse.ArgumentTypeError(str(err)) from None


def add_device_arg(p) -> None:
    p.add_argument("--device", type=device_arg, default="auto",
                   help="where the models run: 'auto' (CUDA when present, default), 'cpu', 'cuda' or 'cuda:N'")


def _user_errors() -> tuple[type[BaseException], ...]:
    """What a command's input can cause: a missing file or folder, a malformed demo file, a config
    value, device or task name that is refused, a bad ``GAP_RL_CPU_ISA``. Each names the file, key
    or value it is about."""
    from gap_rl.config import ConfigError
    from gap_rl.data import DemoDataError
    from gap_rl.devices import DeviceError
    from gap_rl.envs.registry import TaskSpecError
    from gap_rl.envs.tasks import UnknownTaskError
    from gap_rl.numerics import CpuIsaError

    return (FileNotFoundError, NotADirectoryError, DemoDataError, ConfigError, DeviceError, TaskSpecError,
            UnknownTaskError, CpuIsaError)


def reports_user_errors(prog: str, also: tuple[type[BaseException], ...] = ()):
    """Decorates a command's ``main(argv) -> int``: a user's error becomes one line on stderr,
    ``<prog>: error: <message>``, and exit status 2 (argparse's for a bad argument); any other
    exception is a bug and keeps its traceback. ``also``: more types this command counts as
    the user's."""

    def decorate(main):
        @functools.wraps(main)
        def run(argv=None) -> int:
            try:
                return main(argv)
            except Exception as err:  # noqa: BLE001 - re-raised unless it is the user's
                if not isinstance(err, _user_errors() + tuple(also)):
                    raise
                message = err.args[0] if isinstance(err, KeyError) and err.args else err
                print(f"{prog}: error: {message}", file=sys.stderr)
                return 2

        return run

    return decorate


def command_record(p: argparse.ArgumentParser, args: argparse.Namespace) -> dict:
    """What a command's result records of how it was made: the program, every argument (defaults
    included: the config and seeds) and :func:`gap_rl.grid.provenance.software_record` (package
    versions, git state, the host and its CPU numerics)."""
    from gap_rl.grid.provenance import software_record

    return {"program": p.prog, "args": vars(args), **software_record()}

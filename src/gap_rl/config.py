"""The run config: one typed, validated description of an experiment.

A grid file's run config (YAML, see ``configs/base.yaml``) is read with
:meth:`RunConfig.from_dict`, which refuses unknown keys with their dotted path
(``unknown key 'train.stepz'; known: steps, epochs, ...``), checks types and ranges
in one place, and fills every unspecified entry from the defaults declared here, the
single source of defaults for the grid and the loops it calls.
"""

from __future__ import annotations

import dataclasses
import types
import typing
from dataclasses import dataclass, field
from typing import Any

from gap_rl.data._common import FRAME_SOURCES
from gap_rl.devices import AUTOCAST_CHOICES, DeviceError, check_device_name
from gap_rl.objectives.gap_defaults import DEFAULT_DELTA_MIN, DEFAULT_SPREAD_SCALE, DEFAULT_WEIGHTS, GAP_TERMS, PAPER_TERMS


class ConfigError(ValueError):
    """A run config entry is unknown, of the wrong type or out of range (names the dotted key)."""


@dataclass
class DataConfig:
    image_size: int = 84
    total_demos: int = 50  # demos collected for the target task; runs use the first num_demos
    collect_seed: int = 0


@dataclass
class ProxyConfig:
    """GAP pretraining on the proxy task (and the action-pretraining baseline's budget)."""

    task: str = "lift"
    num_demos: int = 100  # episodes of the proxy file: demos, or scenes with frames "resets"
    frames: str = "demos"  # "demos": the scripted expert's; "resets": one reset frame per seed, no expert
    steps: int = 10_000
    batch_size: int = 64
    lr: float = 1e-3
    terms: list = field(default_factory=lambda: list(PAPER_TERMS))  # any of GAP_TERMS
    entities: list | None = None  # mask entities the keypoint groups follow (default: all)
    lambda_center: float = DEFAULT_WEIGHTS["center"]
    lambda_spread: float = DEFAULT_WEIGHTS["spread"]
    lambda_div: float = DEFAULT_WEIGHTS["div"]
    lambda_cover: float = DEFAULT_WEIGHTS["cover"]  # used when terms holds "cover"
    delta_min: float = DEFAULT_DELTA_MIN
    spread_scale: float = DEFAULT_SPREAD_SCALE
    seed: int = 0
    policy_steps: int = 3000  # policy_pretrain: action-loss steps on the proxy demos


@dataclass
class AdapterConfig:
    num_keypoints: int = 16
    hidden_channels: int = 256
    learnable_temperature: bool = False
    pooler: str = "ss"  # policy_pretrain: which pooler it pretrains (ss | afa)
    num_heads: int = 8  # attentive pooler
    out_dim: int | None = None  # attentive / average pooler output (None: 768 / 64)


@dataclass
class PolicyConfig:
    down_dims: list = field(default_factory=lambda: [256, 512, 1024])
    history: int = 2
    horizon: int = 16
    execute: int = 8
    step_embed_dim: int = 256


@dataclass
class TrainConfig:
    """Policy training (also what :func:`gap_rl.loops.train_policy.train_policy` takes)."""

    steps: int | None = 3000
    epochs: int | None = None  # used when steps is null: one epoch = one pass over the demo frames
    batch_size: int = 64
    lr: float = 3e-4
    weight_decay: float = 1e-6
    warmup_steps: int = 100  # linear warm-up, at most a tenth of the steps
    #: length of the cosine learning-rate decay (null: ``steps``, annealed to zero at the
    #: end). Longer than ``steps``: the run is the first ``steps`` of that schedule, which
    #: is what a snapshot of the training-steps curve (configs/grids/curve.yaml) measured
    schedule_steps: int | None = None
    checkpoint_every: int = 500
    ema_decay: float = 0.999
    snapshot_at: list = field(default_factory=list)  # EMA snapshots evaluated for the steps curve

    def resolve_steps(self, frames: int) -> int:
        """``steps``, or ``epochs`` passes over ``frames`` demo frames at ``batch_size``."""
        if self.steps is not None:
            return int(self.steps)
        return int(self.epochs) * -(-int(frames) // int(self.batch_size))

    def snapshots(self, steps: int) -> list[int]:
        """The snapshot steps that fall before the end of a ``steps``-step run, in order."""
        return sorted(int(s) for s in self.snapshot_at if int(s) < steps)


@dataclass
class EvalConfig:
    """Evaluation episodes (also what :func:`gap_rl.loops.evaluate.evaluate_policy` takes)."""

    episodes: int = 20
    seed: int = 100_000  # episode i runs with env seed (and diffusion-noise seed) seed + i
    num_inference_steps: int = 10
    max_episode_steps: int | None = None  # None: the task's limit
    num_envs: int = 1  # episodes run side by side (batched policy calls); the same seeded episodes as 1
    parallel_envs: bool = False  # num_envs > 1: one worker process per env (ParallelEnv) rather than one process
    #: run the backbone and adapters in the env on every frame (the plain transform
    #: composition) rather than in the actor when it replans; both give the same actions
    encode_every_step: bool = False
    #: render only the frames the actor reads when it replans (2 of every 8 by default;
    #: robosuite and ManiSkill envs); the same episodes for less rendering.
    #: Off while the rollouts are kept (videos), which need every frame
    render_only_read_frames: bool = True


def read_section(cls, raw: dict | None, name: str):
    """One section of the run config (e.g. ``read_section(ProxyConfig, cfg["proxy"], "proxy")``),
    checked as :meth:`RunConfig.from_dict` checks it; unknown keys are named ``name.key``."""
    return _build(cls, raw or {}, f"{name}.")


@dataclass
class RunConfig:
    task: str = "can"
    method: str = "gap"
    num_demos: int = 30
    backbone: str = "vc1"
    weights: str | None = None  # None = random init (reported), "pretrained", or a checkpoint path
    backbone_kwargs: dict = field(default_factory=dict)  # passed to the backbone's class
    init_seed: int = 0  # random-init backbones are built under this seed
    backbone_autocast: str | None = None  # None (full precision) or "bf16": changes the features, so it is keyed
    device: str = "auto"  # where the models run (auto | cpu | cuda | cuda:N); not part of any key
    seed: int = 0
    data: DataConfig = field(default_factory=DataConfig)
    proxy: ProxyConfig = field(default_factory=ProxyConfig)
    adapter: AdapterConfig = field(default_factory=AdapterConfig)
    policy: PolicyConfig = field(default_factory=PolicyConfig)
    train: TrainConfig = field(default_factory=TrainConfig)
    eval: EvalConfig = field(default_factory=EvalConfig)

    @classmethod
    def from_dict(cls, raw: dict | None) -> "RunConfig":
        cfg = _build(cls, raw or {}, "")
        cfg.check()
        return cfg

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    def check(self) -> None:
        """Ranges and relations between entries (names and registries are checked by
        :func:`gap_rl.experiment.validate_run`)."""
        positive = {"num_demos": self.num_demos, "data.image_size": self.data.image_size,
                    "data.total_demos": self.data.total_demos, "proxy.num_demos": self.proxy.num_demos,
                    "proxy.steps": self.proxy.steps, "proxy.batch_size": self.proxy.batch_size,
                    "proxy.lr": self.proxy.lr, "proxy.spread_scale": self.proxy.spread_scale,
                    "adapter.num_keypoints": self.adapter.num_keypoints,
                    "adapter.hidden_channels": self.adapter.hidden_channels, "adapter.num_heads": self.adapter.num_heads,
                    "policy.history": self.policy.history, "policy.horizon": self.policy.horizon,
                    "policy.execute": self.policy.execute, "policy.step_embed_dim": self.policy.step_embed_dim,
                    "train.batch_size": self.train.batch_size, "train.lr": self.train.lr,
                    "train.checkpoint_every": self.train.checkpoint_every, "eval.episodes": self.eval.episodes,
                    "eval.num_inference_steps": self.eval.num_inference_steps, "eval.num_envs": self.eval.num_envs}
        for key, value in positive.items():
            if not value > 0:
                raise ConfigError(f"run config {key!r}: must be > 0, got {value!r}")
        for key in (*(f"lambda_{t}" for t in GAP_TERMS), "delta_min"):
            if getattr(self.proxy, key) < 0:
                raise ConfigError(f"run config 'proxy.{key}': must be >= 0, got {getattr(self.proxy, key)!r}")
        for key in ("weight_decay", "warmup_steps"):
            if getattr(self.train, key) < 0:
                raise ConfigError(f"run config 'train.{key}': must be >= 0, got {getattr(self.train, key)!r}")
        if not 0 <= self.train.ema_decay < 1:
            raise ConfigError(f"run config 'train.ema_decay': must be in [0, 1), got {self.train.ema_decay!r}")
        if self.train.steps is None and not self.train.epochs:
            raise ConfigError("run config 'train': give 'steps' or 'epochs'")
        if self.train.steps is not None and self.train.steps <= 0:
            raise ConfigError(f"run config 'train.steps': must be > 0, got {self.train.steps!r}")
        if self.train.schedule_steps is not None and (
                self.train.steps is None or not isinstance(self.train.schedule_steps, int)
                or self.train.schedule_steps < self.train.steps):
            raise ConfigError(f"run config 'train.schedule_steps': needs 'steps' and must be an integer >= it, "
                              f"got {self.train.schedule_steps!r} (steps {self.train.steps!r})")
        if any(not isinstance(s, int) or s <= 0 for s in self.train.snapshot_at):
            raise ConfigError(f"run config 'train.snapshot_at': positive step counts, got {self.train.snapshot_at!r}")
        late = [s for s in self.train.snapshot_at if self.train.steps is not None and s >= self.train.steps]
        if late:  # (with 'epochs' the end is known only from the data: later snapshots are left out then)
            raise ConfigError(f"run config 'train.snapshot_at': {late} not before the run's end (train.steps "
                              f"{self.train.steps}); the final policy is evaluated anyway")
        if not self.policy.down_dims or any(not isinstance(d, int) or d <= 0 for d in self.policy.down_dims):
            raise ConfigError(f"run config 'policy.down_dims': positive channel counts, got {self.policy.down_dims!r}")
        if self.policy.execute > self.policy.horizon:
            raise ConfigError(f"run config 'policy.execute': {self.policy.execute} exceeds the horizon "
                              f"{self.policy.horizon}")
        levels = len(self.policy.down_dims)
        if self.policy.horizon % (2 ** (levels - 1)):
            raise ConfigError(f"run config 'policy.horizon': {self.policy.horizon} must be divisible by "
                              f"{2 ** (levels - 1)}")
        if not 0 < self.num_demos <= self.data.total_demos:
            raise ConfigError(f"run config 'num_demos': {self.num_demos} demos asked but data.total_demos is "
                              f"{self.data.total_demos}")
        try:
            check_device_name(self.device)
        except DeviceError as err:
            raise ConfigError(f"run config 'device': {err}") from None
        if self.backbone_autocast not in AUTOCAST_CHOICES:
            raise ConfigError(f"run config 'backbone_autocast': expected null or 'bf16', got {self.backbone_autocast!r}")
        if self.proxy.frames not in FRAME_SOURCES:
            raise ConfigError(f"run config 'proxy.frames': expected one of {list(FRAME_SOURCES)}, "
                              f"got {self.proxy.frames!r}")
        bad = [t for t in self.proxy.terms if t not in GAP_TERMS]
        if bad or not self.proxy.terms:
            raise ConfigError(f"run config 'proxy.terms': {self.proxy.terms} must be a non-empty subset of {GAP_TERMS}")


def _allowed(tp) -> tuple[type, ...]:
    """The Python types a YAML value may have for a field annotated ``tp``."""
    tp = {"int": int, "float": float, "str": str, "bool": bool, "list": list, "dict": dict}.get(tp, tp) \
        if isinstance(tp, str) else tp
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        return tuple(t for arg in typing.get_args(tp) for t in _allowed(arg))
    if tp is type(None):
        return (type(None),)
    if tp is float:
        return (int, float)
    return (origin or tp,)


def _build(cls, raw: Any, prefix: str):
    if not isinstance(raw, dict):
        where = f"run config {prefix.rstrip('.')!r}" if prefix else "run config"
        raise ConfigError(f"{where}: expected a mapping, got {type(raw).__name__} {raw!r}")
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = [k for k in raw if k not in fields]
    if unknown:
        raise ConfigError(f"unknown key {prefix + str(unknown[0])!r}; known: {', '.join(fields)}")
    hints = typing.get_type_hints(cls)
    values = {}
    for name, value in raw.items():
        tp = hints[name]
        if dataclasses.is_dataclass(tp):
            values[name] = _build(tp, value, f"{prefix}{name}.")
            continue
        allowed = _allowed(tp)
        is_bool_for_number = isinstance(value, bool) and bool not in allowed  # YAML true is not a number here
        if is_bool_for_number or not isinstance(value, allowed):
            names = " or ".join(sorted(t.__name__ for t in allowed))
            raise ConfigError(f"run config {prefix + name!r}: expected {names}, got {type(value).__name__} {value!r}")
        values[name] = float(value) if allowed == (int, float) else value
    return cls(**values)

"""One experiment of the grid: (task, method, backbone, demo count, seed) -> success rate.

A run config is a dict (see ``configs/base.yaml``) checked and completed by
:class:`gap_rl.config.RunConfig` (unknown keys, types, ranges, defaults). Things several runs share are
:class:`Artifact` s -- demo datasets, GAP-pretrained adapters, action-pretrained
adapters -- each built once under ``shared_dir`` and found again by its key. Feature
caches are shared the same way through :mod:`gap_rl.data.feature_cache`. Every stage
resumes: collection appends, training continues from its checkpoint, a finished
evaluation is not redone.
"""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
import time
from collections.abc import Callable, Iterable
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import torch

from gap_rl.atomic import atomic_write_json
from gap_rl.config import AdapterConfig, ProxyConfig, RunConfig, TrainConfig, read_section
from gap_rl.devices import device_record, resolve_device
from gap_rl.filelock import exclusive_lock
from gap_rl.loops.datasets import (
    CAMERAS, demos_with_features, mask_entities, policy_inputs, require_actions, select_entities,
    training_demos_record,
)
from gap_rl.methods import (
    METHODS, PRETRAINABLE_POOLERS, build_policy, get_method, trainable_parameters,
)

def with_defaults(cfg: dict) -> dict:
    """The run config checked (unknown keys, types, ranges) with every unspecified
    entry filled from :class:`gap_rl.config.RunConfig`'s defaults."""
    return RunConfig.from_dict(cfg).to_dict()


@dataclass(frozen=True)
class Artifact:
    kind: str  # "demos" | "gap_adapter" | "proxy_policy_adapter"
    key: str
    config: dict = field(hash=False, compare=False)
    depends: tuple[str, ...] = ()
    device: str = field(default="auto", compare=False)  # where it is built: not part of the key


def _key(kind: str, config: dict) -> str:
    blob = json.dumps(config, sort_keys=True, default=str).encode()
    return f"{kind}-{hashlib.sha256(blob).hexdigest()[:12]}"


def _backbone_cfg(cfg: dict) -> dict:
    from gap_rl.models.backbones.factory import backbone_settings

    return backbone_settings(cfg["backbone"], cfg["weights"], cfg["init_seed"], cfg["backbone_kwargs"],
                             cfg.get("backbone_autocast"))


def validate_run(cfg: dict) -> None:
    """Raise ``ValueError`` naming the offending key before anything runs."""
    from gap_rl.envs import get_task
    from gap_rl.models.backbones import BACKBONES, check_backbone_kwargs

    cfg = with_defaults(cfg)  # unknown keys, types and ranges (gap_rl.config)
    get_task(cfg["task"], asked_by="run config 'task'")
    if cfg["method"] not in METHODS:
        raise ValueError(f"run config 'method': unknown method {cfg['method']!r}; known: {list(METHODS)}")
    if cfg["backbone"] not in BACKBONES:
        raise ValueError(f"run config 'backbone': unknown backbone {cfg['backbone']!r}; known: {BACKBONES}")
    check_backbone_kwargs(cfg["backbone"], cfg["backbone_kwargs"], where="run config 'backbone_kwargs'")
    weights = cfg["weights"]
    if weights not in (None, "pretrained") and not Path(weights).is_file():
        raise ValueError(f"run config 'weights': {weights!r} is neither 'pretrained', null (random init) "
                         "nor an existing checkpoint file")
    method = METHODS[cfg["method"]]
    if method.reads_proxy:
        proxy = cfg["proxy"]
        names = get_task(proxy["task"], asked_by="run config 'proxy.task'").entities
        chosen = proxy.get("entities") or names
        unknown = [e for e in chosen if e not in names]
        if unknown:
            raise ValueError(f"run config 'proxy.entities': {unknown} are not entities of {proxy['task']!r} {names}")
        k = int(cfg["adapter"]["num_keypoints"])
        if method.init_from == "gap_adapter" and k % len(chosen):
            raise ValueError(
                f"run config 'adapter.num_keypoints': {k} keypoints cannot be split evenly over the "
                f"{len(chosen)} entities {list(chosen)} of proxy task {proxy['task']!r}; choose a subset "
                f"with 'proxy.entities'"
            )
        if method.init_from == "proxy_policy_adapter" and proxy["frames"] != "demos":
            raise ValueError(f"run config 'proxy.frames': {proxy['frames']!r} frames carry no expert actions; "
                             f"method {cfg['method']!r} pre-trains on actions and needs 'demos'")
    if method.pooler is None and cfg["adapter"]["pooler"] not in PRETRAINABLE_POOLERS:
        raise ValueError(f"run config 'adapter.pooler': must be one of {sorted(PRETRAINABLE_POOLERS)}")


def fetch_weights(cfgs: Iterable[dict]) -> None:
    """Put every pretrained checkpoint these runs' backbones read on disk, downloading what is
    missing; one that cannot be had raises ``WeightsUnavailableError`` naming the file and
    where to put it. The grid calls this before it builds anything (``ExperimentAPI.prepare``)."""
    from gap_rl.models.backbones import fetch_weights as fetch

    for name, weights in sorted({(c["backbone"], c["weights"]) for c in map(with_defaults, cfgs)}, key=str):
        fetch(name, weights)


# Part of every demo artefact's key. 2: robosuite frames are rendered with the render
# context fix of gap_rl.envs.robosuite_env (_free_render_context); files collected before it
# can hold garbage frames from a garbage-collected context, so they are never reused.
DEMO_FRAMES_VERSION = 2


def _demo_artifact(task: str, num_demos: int, image_size: int, masks: bool, seed: int,
                   source: str = "demos") -> Artifact:
    """A demo file, or with ``source="resets"`` a file of expert-free scenes (GAP's only)."""
    config = {"task": task, "num_demos": num_demos, "image_size": image_size, "masks": masks, "seed": seed,
              "frames": DEMO_FRAMES_VERSION}
    if source != "demos":  # the expert's demo files keep the keys they always had
        config["source"] = source
    return Artifact("demos", _key("demos", config), config)


# Proxy settings added after adapters were first built, with their defaults: left out of an
# adapter's key at that default, so the adapters built before them keep their keys.
PROXY_KEYS_ADDED_LATER = {key: getattr(ProxyConfig(), key) for key in ("lambda_cover",)}
_UNSET = object()


def shared_artifacts(cfg: dict) -> list[Artifact]:
    """What the run needs that other runs may share, dependencies first."""
    cfg = with_defaults(cfg)
    data = cfg["data"]
    out = [_demo_artifact(cfg["task"], data["total_demos"], data["image_size"], True, data["collect_seed"])]
    kind = get_method(cfg["method"]).init_from
    if kind:
        proxy = cfg["proxy"]
        demos = _demo_artifact(proxy["task"], proxy["num_demos"], data["image_size"], True, data["collect_seed"],
                               proxy["frames"])
        # the demo file's key already says which task and frames
        config = {"demos": demos.key, "backbone": _backbone_cfg(cfg), "adapter": cfg["adapter"],
                  "proxy": {k: v for k, v in proxy.items()
                            if k not in ("task", "frames") and PROXY_KEYS_ADDED_LATER.get(k, _UNSET) != v}}
        if kind == "proxy_policy_adapter":
            config["policy"] = cfg["policy"]
        out += [demos, Artifact(kind, _key(kind, config), config, (demos.key,), device=cfg["device"])]
    return out


def artifact_path(artifact: Artifact, shared_dir: Path) -> Path:
    if artifact.kind == "demos":
        return Path(shared_dir) / "demos" / f"{artifact.config['task']}-{artifact.key}.hdf5"
    return Path(shared_dir) / artifact.kind / artifact.key


def artifact_complete(artifact: Artifact, shared_dir: Path) -> bool:
    """Whether ``artifact`` is fully built (read-only check)."""
    path = artifact_path(artifact, Path(shared_dir))
    if artifact.kind == "demos":
        from gap_rl.data import list_demos

        return path.is_file() and len(list_demos(path)) >= artifact.config["num_demos"]
    return (path / "adapter" / "adapter.json").is_file()


def build_artifact(artifact: Artifact, shared_dir: Path) -> Path:
    """Build (or finish building) ``artifact``; quick when it is already there.

    Builders of the same artefact take turns (a file lock): the second finds it complete
    and only reads it. A complete demo file is never reopened for writing.
    """
    shared_dir = Path(shared_dir)
    path = artifact_path(artifact, shared_dir)
    with exclusive_lock(path, what=f"building {artifact.kind} {artifact.key}"):
        if artifact_complete(artifact, shared_dir):
            return path
        c = artifact.config
        if artifact.kind == "demos":
            from gap_rl.collect import collect

            report = collect(c["task"], c["num_demos"], path, seed=c["seed"], image_size=c["image_size"],
                             masks=c["masks"], frames=c.get("source", "demos"))
            if not report.complete:
                raise RuntimeError(f"demo collection for {c['task']} incomplete: {report.summary()}")
            return path
        demos_path = next(p for p in (shared_dir / "demos").glob(f"*-{c['demos']}.hdf5"))
        device = resolve_device(artifact.device)
        if artifact.kind == "gap_adapter":
            _pretrain_gap_artifact(c, demos_path, path, shared_dir, device=device)
        elif artifact.kind == "proxy_policy_adapter":
            _pretrain_policy_artifact(c, demos_path, path, shared_dir, device=device)
        else:
            raise ValueError(f"unknown artifact kind {artifact.kind!r}")
    return path


def _pretrain_gap_artifact(c: dict, demos_path: Path, out: Path, shared_dir: Path, device=None) -> None:
    from gap_rl.loops.pretrain import pretrain_gap
    from gap_rl.models.backbones.factory import backbone_from_config, backbone_meta

    backbone = backbone_from_config(c["backbone"], device=device)
    episodes = demos_with_features(demos_path, backbone, shared_dir / "features")
    proxy = read_section(ProxyConfig, c["proxy"], "proxy")
    adapter = read_section(AdapterConfig, c["adapter"], "adapter")
    entities = select_entities(episodes, mask_entities(demos_path), proxy.entities)
    pretrain_gap(episodes, entities, out, proxy, adapter, cameras=CAMERAS,
                 backbone_meta=backbone_meta(c["backbone"], backbone), device=device,
                 data=training_demos_record(demos_path, len(episodes)))


def _pretrain_policy_artifact(c: dict, demos_path: Path, out: Path, shared_dir: Path, device=None) -> None:
    """Table IV's baseline: the adapter trained with the action loss on the proxy demos."""
    from gap_rl.loops.train_policy import train_policy
    from gap_rl.models.adapters.io import adapter_spec, save_adapters
    from gap_rl.models.backbones.factory import backbone_from_config, backbone_meta

    require_actions(demos_path)
    backbone = backbone_from_config(c["backbone"], device=device)
    episodes = demos_with_features(demos_path, backbone, shared_dir / "features", masks=False)
    channels = episodes[0].get((CAMERAS[0], "features")).shape[-3]
    torch.manual_seed(c["proxy"]["seed"])
    pooler = c["adapter"].get("pooler", "ss")  # the from-scratch method with that pooler: ss or afa
    policy = build_policy(pooler, cameras=CAMERAS, channels=channels, proprio_dim=episodes[0]["observation"].shape[-1],
                          action_dim=episodes[0]["action"].shape[-1], adapter_cfg=c["adapter"], policy_cfg=c["policy"])
    summary = train_policy(episodes, policy, out, TrainConfig(steps=c["proxy"]["policy_steps"]),
                           seed=c["proxy"]["seed"], device=device)
    trained = summary["ema_policy"].encoder.poolers
    save_adapters(out / "adapter", {cam: trained[cam] for cam in CAMERAS}, {
        **adapter_spec(trained[CAMERAS[0]]),
        "backbone": backbone_meta(c["backbone"], backbone),
        "pretraining": {"objective": "diffusion action loss", "fit": summary["fit"]},
    })


def evaluate_once(cfg: dict, policy_dir: Path, eval_file: Path, *, device, episodes: int, seed: int) -> dict:
    """Evaluate the policy saved in ``policy_dir`` with the run's evaluation settings on
    ``episodes`` episodes from env seed ``seed``, unless ``eval_file`` holds its result.

    The evaluation runs in a fresh process (``python -m gap_rl.evaluate``), so that no
    state of the training process can reach it. (The 0% evaluations that led to this
    were garbage frames from a garbage-collected robosuite render context, in fresh
    processes too; fixed in gap_rl.envs.robosuite_env, see docs/results/default.) It ends
    with this process (``--parent-pid``), so a killed grid leaves no evaluation running.
    """
    if eval_file.is_file():
        return json.loads(eval_file.read_text())
    ev = cfg["eval"]
    t0 = time.perf_counter()
    cmd = [sys.executable, "-m", "gap_rl.evaluate", "--policy", str(policy_dir), "--task", cfg["task"],
           "--episodes", str(episodes), "--seed", str(seed),
           "--image-size", str(cfg["data"]["image_size"]), "--inference-steps", str(ev["num_inference_steps"]),
           "--execute", str(cfg["policy"]["execute"]), "--num-envs", str(ev["num_envs"]),
           "--device", str(device), "--out", str(eval_file), "--parent-pid", str(os.getpid())]
    if ev["parallel_envs"]:
        cmd.append("--parallel-envs")
    if not ev["render_only_read_frames"]:
        cmd.append("--render-every-frame")
    if ev["max_episode_steps"] is not None:
        cmd += ["--max-episode-steps", str(ev["max_episode_steps"])]
    done = subprocess.run(cmd, capture_output=True, text=True)
    if done.returncode != 0 or not eval_file.is_file():
        raise RuntimeError(f"evaluation of {policy_dir} failed (exit {done.returncode}):\n{done.stderr[-3000:]}")
    result = json.loads(eval_file.read_text())
    result["seconds"] = time.perf_counter() - t0
    atomic_write_json(eval_file, result)
    return result


def evaluate_more_episodes(cfg: dict, run_dir: Path, episodes: int) -> Path:
    """Evaluate a finished run's final policy on the ``episodes`` held-out seeds after
    every one it has seen, with its own evaluation settings; returns the new file
    (``<run_dir>/more_episodes/eval_s<first seed>.json``, see :mod:`gap_rl.grid.episodes`)."""
    from gap_rl.grid.episodes import more_episodes_path, next_seed

    if episodes < 1:
        raise ValueError(f"episodes: expected a positive count, got {episodes}")
    cfg = with_defaults(cfg)
    run_dir = Path(run_dir)
    result_file = run_dir / "result.json"
    if not result_file.is_file():
        raise FileNotFoundError(f"{result_file}: the run has not finished; nothing to evaluate further")
    seed = next_seed(json.loads(result_file.read_text()), run_dir)
    out = more_episodes_path(run_dir, seed)
    out.parent.mkdir(parents=True, exist_ok=True)
    evaluate_once(cfg, run_dir / "policy", out, device=resolve_device(cfg["device"]), episodes=episodes, seed=seed)
    return out


class SnapshotEvaluations:
    """The evaluations of a run's EMA snapshots (each in its own process, see
    :func:`evaluate_once`), one at a time: with ``background`` in a thread while training
    goes on, else in the caller's thread while training waits.

    A run cut off late in a long schedule keeps the evaluations of the snapshots it got past.
    Leaving the ``with`` block, by return or by error, waits for the evaluation in flight, so
    it lands whole. ``evaluate(step)`` evaluates the snapshot of ``step`` and returns its result.

    Background evaluation is for training on an accelerator. Training on the CPU already uses
    every core it was given, and an evaluation beside it starves it: on 2 cores a 2-thread
    policy training (Square, Lite0 features) ran at 3.7 steps/s alone and 0.54 with a
    snapshot's evaluation beside it, and the evaluation ran slower too. Taking turns keeps
    every thread count, so the numbers are the same as with a background evaluation.
    """

    def __init__(self, evaluate: Callable[[int], dict], *, background: bool = True):
        self._evaluate = evaluate
        self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="snapshot-eval") if background else None
        self._started: dict[int, Future] = {}

    def submit(self, step: int) -> None:
        """Start the evaluation of ``step``'s snapshot after those before it (without
        ``background``: run it to its end); raises when one of them has failed, so a broken
        evaluation stops the run at the latest at the next snapshot."""
        for earlier, started in self._started.items():
            if started.done():
                self._result(earlier)
        if self._pool is not None:
            self._started[step] = self._pool.submit(self._evaluate, step)
            return
        self._started[step] = finished = Future()
        try:
            finished.set_result(self._evaluate(step))
        except Exception as err:  # noqa: BLE001 - kept, and raised named by its step just below
            finished.set_exception(err)
        self._result(step)

    def _result(self, step: int) -> dict:
        try:
            return self._started[step].result()
        except Exception as err:
            raise RuntimeError(f"evaluation of the step-{step} snapshot failed: {err}") from err

    def results(self, steps: Iterable[int]) -> list[dict]:
        """Each of ``steps``' results, in order; a step never submitted (its snapshot was kept
        before the run restarted) is evaluated now."""
        steps = list(steps)
        for step in steps:
            if step not in self._started:
                self.submit(step)
        return [self._result(step) for step in steps]

    def __enter__(self) -> "SnapshotEvaluations":
        return self

    def __exit__(self, *exc) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True)


def run_experiment(cfg: dict, run_dir: Path, shared_dir: Path) -> dict:
    """Train and evaluate one run; returns its metrics (see the module docstring).

    ``keypoint_metrics`` (keypoint methods) are measured on the last training demo of the
    target task, before fine-tuning (zero-shot for ``gap``) and after.
    """
    from torchrl.record.loggers.csv import CSVLogger

    from gap_rl.loops.pretrain import keypoint_quality
    from gap_rl.loops.train_policy import train_policy
    from gap_rl.models.adapters.io import adapter_record, load_adapters
    from gap_rl.models.backbones.factory import backbone_meta
    from gap_rl.loops.train_policy import snapshot_path
    from gap_rl.policy.io import load_policy, load_policy_weights, policy_meta, save_policy

    cfg = with_defaults(cfg)
    validate_run(cfg)
    device = resolve_device(cfg["device"])
    run_dir, shared_dir = Path(run_dir), Path(shared_dir)
    timings = {}
    t0 = time.perf_counter()
    artifacts = shared_artifacts(cfg)
    for art in artifacts:
        build_artifact(art, shared_dir)
    timings["artifacts_s"] = time.perf_counter() - t0
    t_features = time.perf_counter()

    target = artifact_path(artifacts[0], shared_dir)
    method = get_method(cfg["method"])
    e2e = method.trains_backbone
    episodes, channels, frozen, backbones, bb_cfg = policy_inputs(
        cfg["method"], _backbone_cfg(cfg), target, shared_dir / "features", num_demos=cfg["num_demos"],
        masks=True, device=device)  # target demos carry masks: the keypoint metrics use them
    timings["features_s"] = time.perf_counter() - t_features  # the target demos' feature cache (or frames)
    demos = training_demos_record(target, cfg["num_demos"])  # what was just read, for the result
    reference = backbones[CAMERAS[0]] if e2e else frozen
    provenance = reference.provenance
    pretrained, init = None, None
    if method.init_from:
        adapter_dir = artifact_path(artifacts[-1], shared_dir) / "adapter"
        pretrained, adapter_meta = load_adapters(adapter_dir)
        init = {"kind": artifacts[-1].kind, "key": artifacts[-1].key, **adapter_record(adapter_dir, adapter_meta)}

    torch.manual_seed(cfg["seed"])
    policy = build_policy(
        cfg["method"], cameras=CAMERAS, channels=channels, proprio_dim=episodes[0]["observation"].shape[-1],
        action_dim=episodes[0]["action"].shape[-1], adapter_cfg=cfg["adapter"], policy_cfg=cfg["policy"],
        e2e_backbones=backbones, pretrained_adapters=pretrained,
    )
    keypoints = {}
    entities = mask_entities(target)
    if method.has_keypoints(cfg["adapter"]) and cfg["adapter"]["num_keypoints"] % len(entities) == 0:
        keypoints["before_finetune"] = keypoint_quality(policy.encoder.poolers, episodes[-1:], CAMERAS, entities)

    ev = cfg["eval"]
    meta = policy_meta(
        cfg["method"], CAMERAS, channels, episodes, cfg["adapter"], cfg["policy"], backbone_meta(bb_cfg, reference),
        task=cfg["task"], num_demos=cfg["num_demos"], seed=cfg["seed"], image_size=cfg["data"]["image_size"])

    def snapshot_dir(step: int) -> Path:
        return run_dir / "snapshots" / f"policy_{step:07d}"

    def save_snapshot(step: int, snapshot) -> None:
        save_policy(snapshot_dir(step), snapshot, {**meta, "snapshot_step": step})

    def evaluate_snapshot(step: int) -> dict:
        if not (snapshot_dir(step) / "policy.json").is_file():  # kept before a restart: rebuild it
            snapshot = load_policy_weights(snapshot_path(run_dir, step), load_policy(run_dir / "policy")[0])
            save_snapshot(step, snapshot)
        return evaluate_once(cfg, snapshot_dir(step), run_dir / f"eval_step_{step:07d}.json", device=device,
                             episodes=ev["episodes"], seed=ev["seed"])

    t1 = time.perf_counter()
    train_cfg = read_section(TrainConfig, cfg["train"], "train")
    with SnapshotEvaluations(evaluate_snapshot, background=device.type != "cpu") as snapshots:
        def on_snapshot(step: int, snapshot) -> None:
            save_snapshot(step, snapshot)  # now: the EMA weights move on when training does
            snapshots.submit(step)

        summary = train_policy(episodes, policy, run_dir, train_cfg, seed=cfg["seed"],
                               logger=CSVLogger("train", log_dir=str(run_dir)), device=device,
                               on_snapshot=on_snapshot)
        timings["train_s"] = time.perf_counter() - t1
        steps = summary["config"]["resolved_steps"]
        snapshot_at = train_cfg.snapshots(steps)
        trained = summary["ema_policy"]
        save_policy(run_dir / "policy", trained, meta)
        if "before_finetune" in keypoints:
            keypoints["after_finetune"] = keypoint_quality(trained.encoder.poolers, episodes[-1:], CAMERAS, entities)

        evaluation = evaluate_once(cfg, run_dir / "policy", run_dir / "eval.json", device=device,
                                   episodes=ev["episodes"], seed=ev["seed"])
        # the training-steps curve: the same evaluation of the EMA snapshots kept on the way
        curve = [{"step": step, **{k: res[k] for k in ("successes", "episodes", "success_rate")}}
                 for step, res in zip(snapshot_at, snapshots.results(snapshot_at))]
    curve.append({"step": steps, **{k: evaluation[k] for k in ("successes", "episodes", "success_rate")}})
    timings["eval_s"] = evaluation.get("seconds")
    return {
        "success_rate": evaluation["success_rate"], "successes": evaluation["successes"],
        "episodes": evaluation["episodes"], "evaluation": evaluation,
        "param_counts": trainable_parameters(policy), "provenance": provenance,
        "demos": demos,
        **({"init": init} if init else {}),
        "training": {k: v for k, v in summary["fit"].items()}, "timings": timings,
        "device": device_record(device, cfg["backbone_autocast"]),
        **({"curve": curve} if snapshot_at else {}),
        **({"keypoint_metrics": keypoints} if keypoints else {}),
    }

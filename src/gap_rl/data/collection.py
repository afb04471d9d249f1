"""Collect scripted-expert demonstrations into a robomimic-layout HDF5 file.

>>> from gap_rl.data.collection import collect
>>> report = collect("can", 50, "data/can.hdf5", image_size=84, masks=True, seed=0)
>>> print(report.summary())

The command ``gap-collect`` (:mod:`gap_rl.cli.collect`) wraps :func:`collect`.

Only successful episodes are kept. Try ``i`` (counted over the whole life of the file,
failures included) runs with episode seed ``seed + i``, so a file is a function of
(task, options, seed, num_demos) alone. The try counter and the base seed are kept in
the file (``data.attrs["collect_tries"]``, ``data.attrs["collect_seed"]``, per demo
``seed`` and ``try_index``), so an interrupted run (Ctrl-C, crash) can be rerun with
the same arguments: it appends until the file holds ``num_demos``, running the same
tries (same seeds) an uninterrupted run would have. A try that was cut off mid-episode
is redone. The demos are then identical to an uninterrupted run's only if an episode
is a function of its seed alone, independent of the episodes the env ran before it.
Files keep the default robomimic camera names (``agentview_image``,
``robot0_eye_in_hand_image``) whatever the simulator; the task's own camera names are
recorded in ``env_args["env_kwargs"]["cameras"]``.
See :mod:`gap_rl.data.hdf5_writer` for what keeps already-written demos safe.
"""

from __future__ import annotations

import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping

from tqdm.auto import tqdm

from gap_rl.data._common import FRAME_SOURCES
from gap_rl.data.hdf5_writer import DemoWriter

__all__ = ["FRAME_SOURCES", "CollectReport", "collect", "env_args_for"]


@dataclass
class CollectReport:
    out: Path
    target: int
    num_demos: int  # demos in the file at the end
    new_demos: int  # demos written by this call
    tries: int  # episodes run by this call
    total_tries: int  # episodes run over the whole life of the file
    elapsed_s: float
    removed_partial: list[str] = field(default_factory=list)

    @property
    def complete(self) -> bool:
        return self.num_demos >= self.target

    def summary(self) -> str:
        rate = f"{self.new_demos / self.tries:.0%}" if self.tries else "n/a"
        state = "done" if self.complete else "INCOMPLETE"
        return (
            f"{self.out}: {self.num_demos}/{self.target} demos ({state}); this run: "
            f"{self.new_demos} successes in {self.tries} tries (success rate {rate}), "
            f"{self.elapsed_s:.1f}s; {self.total_tries} tries over the file's life"
        )


def _spec_field(spec: Any, name: str, default: Any = None) -> Any:
    value = getattr(spec, name, default)
    if isinstance(value, tuple):
        value = list(value)
    elif isinstance(value, Mapping):  # e.g. TaskSpec.cameras, a read-only mapping
        value = dict(value)
    return value


def env_args_for(
    task: str, spec: Any, *, image_size: int, masks: bool, max_episode_steps: int | None,
    frames: str = "demos",
) -> dict[str, Any]:
    """robomimic-style ``env_args`` (``env_name``, ``type``, ``env_kwargs``) plus our options."""
    simulator = _spec_field(spec, "simulator", "unknown")
    ours = {"task": task, "simulator": simulator, "entities": _spec_field(spec, "entities")}
    if frames != "demos":  # demo files keep the layout they always had
        ours["frames"] = frames
    return {
        "env_name": _spec_field(spec, "sim_id", task),
        # robomimic's EnvType: 1 = robosuite; other simulators keep their name
        "type": 1 if simulator == "robosuite" else simulator,
        "env_kwargs": {
            "image_size": int(image_size),
            "masks": bool(masks),
            "max_episode_steps": max_episode_steps
            if max_episode_steps is not None
            else _spec_field(spec, "max_episode_steps"),
            "cameras": _spec_field(spec, "cameras"),
        },
        "gap_rl": ours,
    }


def _resume_point(writer: DemoWriter) -> int:
    tries = int(writer.get_meta("collect_tries", 0) or 0)
    for name in writer.demo_names:
        attrs = writer.demo_attrs(name)
        if "try_index" in attrs:
            tries = max(tries, int(attrs["try_index"]) + 1)
    return tries


def collect(
    task: str,
    num_demos: int,
    out: str | Path,
    *,
    seed: int = 0,
    image_size: int = 84,
    masks: bool = False,
    max_tries: int | None = None,
    max_episode_steps: int | None = None,
    env_factory: Callable[..., Any] | None = None,
    expert_factory: Callable[[str, Any], Any] | None = None,
    episode_runner: Callable[[Any, Any, int], tuple[Any, bool]] | None = None,
    task_spec: Any = None,
    progress: bool = True,
    frames: str = "demos",
) -> CollectReport:
    """Run the task's expert until ``out`` holds ``num_demos`` successful demos.

    Args:
        task: key of ``gap_rl.envs.TASKS``.
        num_demos: demos the file should hold at the end (existing ones count).
        out: HDF5 file; created or appended to.
        seed: base seed; try ``i`` uses ``seed + i``. A file started with one seed
            refuses another (``ValueError``).
        image_size, masks, max_episode_steps: passed to the env factory; also recorded
            in ``env_args``, which must match the file's on resume.
        max_tries: episodes this call may run (default ``10 * demos still missing``).
            Running out is not an error: the report says the file is incomplete.
        env_factory: ``(task, image_size=, masks=, max_episode_steps=, seed=) -> env``;
            default ``gap_rl.envs.make_env``.
        expert_factory: ``(task, env) -> expert``; default :func:`gap_rl.envs.make_expert`
            (an expert given to :func:`gap_rl.envs.register_task`, else the shipped one).
        episode_runner: ``(env, expert, seed) -> (trajectory TensorDict [T], success)``;
            default ``gap_rl.envs.experts.run_episode``.
        task_spec: object with ``sim_id``, ``simulator``, ``cameras``, ``entities``,
            ``max_episode_steps``; default ``gap_rl.envs.TASKS[task]`` (when the envs
            package is importable or the factories are not injected).
        progress: show a tqdm bar (demos, tries, success rate, ETA); ``TQDM_DISABLE`` (what the
            grid's ``--no-progress`` sets) hides it too.
        frames: ``"demos"`` (the expert's successful episodes) or ``"resets"``: ``num_demos``
            scenes, each the reset frame at one seed with no expert
            (:mod:`gap_rl.envs.experts.scenes`); their actions only hold the robot still, so
            such a file serves GAP's pre-training and never a policy.
    """
    start_time = time.monotonic()
    out = Path(out)
    if num_demos <= 0:
        raise ValueError(f"num_demos must be positive, got {num_demos}")
    if frames not in FRAME_SOURCES:
        raise ValueError(f"frames must be one of {list(FRAME_SOURCES)}, got {frames!r}")
    if task_spec is None:
        injected = env_factory is not None and expert_factory is not None and episode_runner is not None
        try:
            from gap_rl.envs import UnknownTaskError, get_task

            task_spec = get_task(task)
        except (ImportError, UnknownTaskError):
            if not injected:
                raise
            task_spec = None
    env_args = env_args_for(
        task, task_spec, image_size=image_size, masks=masks, max_episode_steps=max_episode_steps, frames=frames
    )
    entities = _spec_field(task_spec, "entities") if masks else None

    with DemoWriter(out, env_args, entities=entities) as writer:
        stored_seed = writer.get_meta("collect_seed")
        if stored_seed is None:
            writer.set_meta("collect_seed", int(seed))
        elif int(stored_seed) != int(seed):
            raise ValueError(
                f"{out} was collected with --seed {stored_seed}; resuming it with --seed {seed} "
                f"would break repeatability. Use the same seed or another file."
            )
        try_index = _resume_point(writer)
        have = len(writer)
        report = CollectReport(out, num_demos, have, 0, 0, try_index, 0.0, list(writer.removed))
        missing = num_demos - have
        if missing <= 0:
            report.elapsed_s = time.monotonic() - start_time
            return report
        budget = 10 * missing if max_tries is None else int(max_tries)

        if env_factory is None:
            from gap_rl.envs import make_env as env_factory
        if frames == "resets":
            from gap_rl.envs.experts.scenes import HoldStill, run_scene

            expert_factory = expert_factory or (lambda _task, env: HoldStill(env))
            episode_runner = episode_runner or run_scene
        if expert_factory is None:
            from gap_rl.envs import make_expert as expert_factory
        if episode_runner is None:
            from gap_rl.envs.experts import run_episode as episode_runner

        def make():
            return env_factory(
                task, image_size=image_size, masks=masks, max_episode_steps=max_episode_steps, seed=seed
            )

        env = make()
        bar = tqdm(
            total=num_demos, initial=have, unit="scene" if frames == "resets" else "demo", desc=f"collect {task}",
            dynamic_ncols=True, **({} if progress else {"disable": True}),
        )
        try:
            expert = expert_factory(task, env)
            while len(writer) < num_demos and report.tries < budget:
                episode_seed = int(seed) + try_index
                try:
                    trajectory, success = episode_runner(env, expert, episode_seed)
                except Exception as err:
                    if type(err).__name__ != "GarbageFrameError":
                        raise
                    # A simulator that rendered implausible frames is rebuilt (fresh GL
                    # context and model) and the same seed tried again; a seed that fails
                    # in a fresh simulator too counts as a failed try.
                    _close(env)
                    env = make()
                    expert = expert_factory(task, env)
                    try:
                        trajectory, success = episode_runner(env, expert, episode_seed)
                    except Exception as again:
                        if type(again).__name__ != "GarbageFrameError":
                            raise
                        warnings.warn(f"collect {task}: seed {episode_seed} skipped: {again}", stacklevel=2)
                        trajectory, success = None, False
                report.tries += 1
                if success:
                    writer.append(trajectory, seed=episode_seed, try_index=try_index)
                    report.new_demos += 1
                    bar.update(1)
                try_index += 1
                writer.set_meta("collect_tries", try_index)
                bar.set_postfix(
                    successes=report.new_demos, tries=report.tries,
                    rate=f"{report.new_demos / report.tries:.0%}",
                )
        finally:
            bar.close()
            _close(env)
            report.num_demos = len(writer)
            report.total_tries = try_index
            report.elapsed_s = time.monotonic() - start_time
    return report


def _close(env) -> None:
    close = getattr(env, "close", None)
    if callable(close):
        try:
            close()
        except Exception:  # closing a broken simulator must not hide the real error
            pass

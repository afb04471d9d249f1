"""Adding tasks (and their scripted experts) at run time.

>>> import dataclasses
>>> from gap_rl.envs import TASKS, make_env, register_task
>>> from gap_rl.envs.experts import LiftExpert
>>> spec = dataclasses.replace(TASKS["lift"], name="lift_iiwa", proprio_dim=13,
...                            sim_kwargs={"robots": "IIWA"})
>>> register_task(spec, expert=LiftExpert)
>>> env = make_env("lift_iiwa", masks=True)

A registered task is in :data:`gap_rl.envs.TASKS` at once, so everything that looks
tasks up there (``make_env``, ``make_expert``, ``collect``, the grid's run validation)
sees it. Registration lasts for the process: a worker process that builds envs must
register the task itself (import the module that registers it).

An expert factory is ``env -> expert`` (an object with ``reset(td)`` and
``act(td) -> action``, see :class:`gap_rl.envs.experts.Expert`), e.g. an expert class.
:func:`make_expert` uses the registered one first, else the shipped scripted expert for
the task's simulator id (robosuite ``Lift``, ``PickPlaceCan``, ``NutAssemblySquare``,
``ToolHang``; ManiSkill ``StackCube-v1``, ``PickCube-v1``, ``PlaceSphere-v1``).
"""

from __future__ import annotations

import dataclasses
import math
import re
from types import MappingProxyType
from typing import Any, Callable, Mapping

from .tasks import _REGISTRY, PROPRIO_LAYOUTS, SHIPPED_TASKS, SIMULATORS, TASKS, TaskSpec, get_task

__all__ = [
    "TaskSpecError",
    "make_expert",
    "register_expert",
    "register_task",
    "task_spec",
    "unregister_task",
]

ExpertFactory = Callable[[Any], Any]

_EXPERTS: dict[str, ExpertFactory] = {}
_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.\-]*\Z")
_FIELDS = tuple(f.name for f in dataclasses.fields(TaskSpec))
_REQUIRED = tuple(
    f.name for f in dataclasses.fields(TaskSpec)
    if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING
)
_REQUIRED_CAMERAS = ("agentview", "wrist")


class TaskSpecError(ValueError):
    """A task spec that cannot be registered; ``task`` and ``field`` name the culprit."""

    def __init__(self, task: Any, field: str | None, message: str):
        self.task = task
        self.field = field
        where = f"task spec {task!r}" + (f", field {field!r}" if field else "")
        super().__init__(f"{where}: {message}")


# --------------------------------------------------------------------------- checking

def _positive_int(task, field: str, value) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value <= 0:
        raise TaskSpecError(task, field, f"must be a positive int, got {value!r}")
    return value


def _text(task, field: str, value) -> str:
    if not isinstance(value, str) or not value:
        raise TaskSpecError(task, field, f"must be a non-empty string, got {value!r}")
    return value


def _names(task, field: str, value) -> tuple[str, ...]:
    """A non-empty sequence of non-empty strings (a bare string is refused: "ab" is not ("ab",))."""
    if isinstance(value, (str, bytes)) or not isinstance(value, (list, tuple)) or not value:
        raise TaskSpecError(task, field, f"must be a non-empty list of names, got {value!r}")
    for item in value:
        if not isinstance(item, str) or not item:
            raise TaskSpecError(task, field, f"every name must be a non-empty string, got {item!r} in {list(value)}")
    return tuple(value)


def _cameras(task, value) -> Mapping[str, str]:
    if not isinstance(value, Mapping) or not value:
        raise TaskSpecError(
            task, "cameras",
            f"must map our camera names {list(_REQUIRED_CAMERAS)} to simulator camera names, got {value!r}",
        )
    missing = [c for c in _REQUIRED_CAMERAS if c not in value]
    if missing:
        raise TaskSpecError(task, "cameras", f"missing {missing} (the policies read both "
                            f"{list(_REQUIRED_CAMERAS)}); got {dict(value)}")
    for ours, sim in value.items():
        _text(task, "cameras", ours)
        _text(task, f"cameras[{ours!r}]", sim)
    # agent view first: the frame check and the policies take it as the main camera
    order = list(_REQUIRED_CAMERAS) + [c for c in value if c not in _REQUIRED_CAMERAS]
    return MappingProxyType({c: value[c] for c in order})


def _entities(task, entities, sources) -> tuple[tuple[str, ...], Mapping[str, tuple[str, ...]]]:
    entities = _names(task, "entities", entities)
    if entities[0] != "robot":
        raise TaskSpecError(task, "entities", f"must start with 'robot' (mask channel 0), got {list(entities)}")
    repeated = sorted({e for e in entities if entities.count(e) > 1})
    if repeated:
        raise TaskSpecError(task, "entities", f"names must be unique, {repeated} repeat in {list(entities)}")
    if not isinstance(sources, Mapping):
        raise TaskSpecError(task, "entity_sources",
                            f"must map each entity to its simulator names, got {sources!r}")
    objects = entities[1:]
    if "robot" in sources:
        raise TaskSpecError(task, "entity_sources",
                            "must not list 'robot' (it is read from the simulator's robot model)")
    missing = [e for e in objects if e not in sources]
    extra = [e for e in sources if e not in objects]
    if missing or extra:
        raise TaskSpecError(
            task, "entity_sources",
            f"keys must be the entities after 'robot' {list(objects)}; "
            + (f"missing {missing}" if missing else "") + ("; " if missing and extra else "")
            + (f"not entities {extra}" if extra else ""),
        )
    frozen = {}
    for entity in objects:
        names = sources[entity]
        frozen[entity] = (names,) if isinstance(names, str) else _names(task, f"entity_sources[{entity!r}]", names)
    return entities, MappingProxyType(frozen)


def _table_color(task, value):
    if value is None:
        return None
    try:
        rgba = tuple(float(v) for v in value)
    except (TypeError, ValueError):
        rgba = ()
    if len(rgba) != 4 or not all(0.0 <= v <= 1.0 for v in rgba):
        raise TaskSpecError(task, "table_color", f"must be None or RGBA, 4 numbers in [0, 1], got {value!r}")
    return rgba


def _camera_fov(task, value, simulator: str, cameras: Mapping[str, str]) -> Mapping[str, float]:
    if not isinstance(value, Mapping):
        raise TaskSpecError(task, "camera_fov", f"must map camera names to radians, got {value!r}")
    if value and simulator != "maniskill":
        raise TaskSpecError(task, "camera_fov", f"only ManiSkill cameras take a field of view here, not {simulator}'s")
    checked = {}
    for camera, fov in value.items():
        if camera not in cameras:
            raise TaskSpecError(task, f"camera_fov[{camera!r}]", f"not one of the task's cameras {list(cameras)}")
        if isinstance(fov, bool) or not isinstance(fov, (int, float)) or not 0.0 < float(fov) < math.pi:
            raise TaskSpecError(task, f"camera_fov[{camera!r}]", f"must be radians in (0, pi), got {fov!r}")
        checked[camera] = float(fov)
    return MappingProxyType(checked)


def task_spec(spec: TaskSpec | Mapping[str, Any]) -> TaskSpec:
    """Check ``spec`` and return it as a frozen :class:`TaskSpec` (mappings read-only,
    sequences tuples). A mapping gives the fields by name (as a YAML config would).

    Raises :class:`TaskSpecError` naming the field: a missing or unknown field, no
    ``cameras`` / ``entities``, an unknown simulator, entities without sources...
    Whether ``sim_id`` and the entity sources exist in the simulator is only known
    once :func:`gap_rl.envs.make_env` builds it (which then names the missing ones).
    """
    if isinstance(spec, TaskSpec):
        fields = {name: getattr(spec, name) for name in _FIELDS}
    elif isinstance(spec, Mapping):
        task = spec.get("name", "?")
        unknown = sorted(set(spec) - set(_FIELDS))
        if unknown:
            raise TaskSpecError(task, unknown[0], f"unknown field(s) {unknown}; a task spec has {list(_FIELDS)}")
        missing = [name for name in _REQUIRED if name not in spec]
        if missing:
            raise TaskSpecError(task, missing[0], f"missing required field(s) {missing}")
        fields = {name: spec[name] for name in _FIELDS if name in spec}
    else:
        raise TypeError(f"register_task: expected a TaskSpec or a mapping of its fields, got {type(spec).__name__}")

    name = fields["name"]
    if not isinstance(name, str) or not _NAME.match(name):
        raise TaskSpecError(name, "name", "must be letters, digits, '_', '.' or '-' (it names files), "
                            f"starting with a letter or digit; got {name!r}")
    if fields["simulator"] not in SIMULATORS:
        raise TaskSpecError(name, "simulator", f"unknown simulator {fields['simulator']!r}; known: {list(SIMULATORS)}")
    _text(name, "sim_id", fields["sim_id"])
    fields["cameras"] = _cameras(name, fields["cameras"])
    fields["entities"], fields["entity_sources"] = _entities(name, fields["entities"], fields["entity_sources"])
    for key in ("max_episode_steps", "action_dim", "proprio_dim"):
        if key in fields:
            _positive_int(name, key, fields[key])
    if "proprio" in fields and fields["proprio"] not in PROPRIO_LAYOUTS:
        raise TaskSpecError(name, "proprio", f"unknown proprio layout {fields['proprio']!r}; known: {list(PROPRIO_LAYOUTS)}")
    if "table_color" in fields:
        fields["table_color"] = _table_color(name, fields["table_color"])
    if "sim_kwargs" in fields:
        kwargs = fields["sim_kwargs"]
        if not isinstance(kwargs, Mapping) or not all(isinstance(k, str) for k in kwargs):
            raise TaskSpecError(name, "sim_kwargs", f"must be a mapping of keyword arguments, got {kwargs!r}")
        fields["sim_kwargs"] = MappingProxyType(dict(kwargs))
    if "camera_fov" in fields:
        fields["camera_fov"] = _camera_fov(name, fields["camera_fov"], fields["simulator"], fields["cameras"])
    return TaskSpec(**fields)


# --------------------------------------------------------------------------- tasks

def register_task(
    spec: TaskSpec | Mapping[str, Any],
    *,
    expert: ExpertFactory | None = None,
    overwrite: bool = False,
) -> TaskSpec:
    """Add ``spec`` to :data:`gap_rl.envs.TASKS` under ``spec.name``; returns the stored spec.

    Args:
        spec: a :class:`TaskSpec` or a mapping of its fields; checked by :func:`task_spec`.
        expert: ``env -> expert`` used by :func:`make_expert` (and so by ``collect``)
            for this task; without one the shipped expert of ``spec.sim_id`` is used,
            if there is one.
        overwrite: replace a task of that name (shipped or registered) instead of
            refusing it; its registered expert goes too unless ``expert`` is given.

    Raises:
        ValueError: the name is taken and ``overwrite`` is False.
        TaskSpecError: the spec is malformed (the message names the field).
    """
    checked = task_spec(spec)
    if expert is not None and not callable(expert):
        raise TypeError(f"register_task({checked.name!r}): expert must be callable (env -> expert), got {expert!r}")
    if checked.name in _REGISTRY and not overwrite:
        origin = "a shipped task" if checked.name in SHIPPED_TASKS else "already registered"
        raise ValueError(
            f"register_task: task {checked.name!r} exists ({origin}); pick another name or pass "
            f"overwrite=True to replace it"
        )
    _REGISTRY[checked.name] = checked
    _EXPERTS.pop(checked.name, None)
    if expert is not None:
        _EXPERTS[checked.name] = expert
    return checked


def unregister_task(name: str) -> None:
    """Undo :func:`register_task`: a registered task is removed, an overwritten shipped
    task gets its shipped spec back (and loses the registered expert)."""
    if name not in _REGISTRY:
        raise KeyError(f"unregister_task: no task {name!r}; known tasks: {sorted(TASKS)}")
    _EXPERTS.pop(name, None)
    if name in SHIPPED_TASKS:
        _REGISTRY[name] = SHIPPED_TASKS[name]
    else:
        del _REGISTRY[name]


# --------------------------------------------------------------------------- experts

def register_expert(task: str, expert: ExpertFactory, *, overwrite: bool = False) -> None:
    """Give ``task`` (shipped or registered) the scripted expert ``expert`` (``env -> expert``)."""
    get_task(task, asked_by="register_expert (register the task first)")
    if not callable(expert):
        raise TypeError(f"register_expert({task!r}): expert must be callable (env -> expert), got {expert!r}")
    if task in _EXPERTS and not overwrite:
        raise ValueError(f"register_expert: task {task!r} has a registered expert already; pass overwrite=True")
    _EXPERTS[task] = expert


def make_expert(task: str, env):
    """The scripted expert of ``task`` acting in ``env``: the registered one, else the
    shipped one for the task's simulator id (:func:`gap_rl.envs.experts.make_expert`)."""
    spec = get_task(task)
    factory = _EXPERTS.get(task)
    if factory is not None:
        return factory(env)
    from .experts import make_expert as shipped_expert

    try:
        return shipped_expert(task, env)
    except KeyError as err:
        if err.args and err.args[0] == spec.sim_id:  # no shipped expert for this simulator id
            raise ValueError(
                f"task {task!r}: no scripted expert for {spec.simulator} {spec.sim_id!r}; give one with "
                f"register_task(spec, expert=...) or register_expert({task!r}, ...)"
            ) from err
        raise

"""The four experiment functions the grid runner calls, bundled so tests can swap them.

The real ones live in :mod:`gap_rl.experiment` and are imported only when first used,
so planning, dry runs and reports never import torch or the simulators.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

__all__ = ["ExperimentAPI", "ApiUnavailable", "real_api", "load_api"]


class ApiUnavailable(RuntimeError):
    """``gap_rl.experiment`` (or the object named by ``--api``) cannot be imported."""


@dataclass(frozen=True)
class ExperimentAPI:
    """``validate(cfg)``, ``artifacts(cfg) -> [Artifact]``, ``build(artifact, shared_dir)``,
    ``run(cfg, run_dir, shared_dir) -> metrics``, and optionally ``prepare(cfgs)``: fetch what
    the unfinished runs need from outside the grid (pretrained weights) before anything is
    built, raising ``FileNotFoundError`` or ``ValueError`` when it cannot.

    Artifacts are duck-typed: anything with ``.kind``, ``.key``, ``.config``, ``.depends``.
    All four must be picklable (module-level functions) for ``--workers > 1`` and Ray.
    """

    validate: Callable[[dict], None]
    artifacts: Callable[[dict], list]
    build: Callable[[Any, Path], Path]
    run: Callable[[dict, Path, Path], dict]
    name: str = "custom"
    prepare: Callable[[list[dict]], None] | None = None


def _lazy(attr: str):
    def call(*args, **kwargs):
        try:
            mod = importlib.import_module("gap_rl.experiment")
        except ImportError as e:
            raise ApiUnavailable(
                f"gap_rl.experiment cannot be imported ({e}); the grid runner needs its "
                "validate_run / shared_artifacts / build_artifact / run_experiment"
            ) from e
        fn = getattr(mod, attr, None)
        if fn is None:
            raise ApiUnavailable(f"gap_rl.experiment has no {attr}()")
        return fn(*args, **kwargs)

    call.__name__ = call.__qualname__ = f"lazy_{attr}"
    return call


# Module-level so that they pickle by reference.
lazy_validate_run = _lazy("validate_run")
lazy_shared_artifacts = _lazy("shared_artifacts")
lazy_build_artifact = _lazy("build_artifact")
lazy_run_experiment = _lazy("run_experiment")
lazy_fetch_weights = _lazy("fetch_weights")
lazy_evaluate_more_episodes = _lazy("evaluate_more_episodes")  # bench/more_episodes.py, not a grid stage


def real_api() -> ExperimentAPI:
    return ExperimentAPI(
        validate=lazy_validate_run,
        artifacts=lazy_shared_artifacts,
        build=lazy_build_artifact,
        run=lazy_run_experiment,
        name="gap_rl.experiment",
        prepare=lazy_fetch_weights,
    )


def real_api_available() -> tuple[bool, str]:
    try:
        mod = importlib.import_module("gap_rl.experiment")
    except ImportError as e:
        return False, f"gap_rl.experiment not importable: {e}"
    missing = [
        a for a in ("validate_run", "shared_artifacts", "build_artifact", "run_experiment")
        if not hasattr(mod, a)
    ]
    if missing:
        return False, f"gap_rl.experiment lacks {missing}"
    return True, ""


def load_api(spec: str | None) -> ExperimentAPI:
    """``None`` -> :func:`real_api`; ``"module:attr"`` -> that ExperimentAPI (or a callable
    returning one). Used by ``bench/run.py --api`` (tests point it at fakes)."""
    if not spec:
        return real_api()
    mod_name, sep, attr = spec.partition(":")
    if not sep:
        raise ApiUnavailable(f"--api expects module:attribute, got {spec!r}")
    try:
        obj = getattr(importlib.import_module(mod_name), attr)
    except (ImportError, AttributeError) as e:
        raise ApiUnavailable(f"--api {spec}: {e}") from e
    if not isinstance(obj, ExperimentAPI) and callable(obj):
        obj = obj()
    if not isinstance(obj, ExperimentAPI):
        raise ApiUnavailable(f"--api {spec} is not an ExperimentAPI")
    return obj

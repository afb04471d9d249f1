"""Grid files: a base run config, axes to take the product of, extra and excluded runs.

A grid file is YAML::

    name: default                 # optional; the file name otherwise
    description: ...
    extends: [base]               # run-config YAML files merged under `base` (configs/<x>.yaml)
    base: {...}                   # the run config every run starts from
    axes:                         # product of these, in file order
      task: [can]                 # dotted path -> values that replace it
      proxy.terms: [[center], [center, div]]
      proxy: [{task: lift}, {task: place_sphere}]   # mapping values are merged at the path
      _variant:                   # a key starting with "_" names the run config root
        - {method: ss, backbone: r3m}
        - {method: gap, backbone: vc1}
    include:                      # extra runs: overrides of `base`, optionally with own axes
      - {task: square, num_demos: 100, axes: {seed: [0, 1, 2]}}
    exclude:                      # drop runs matching every key; a list value matches any of
      - {method: afa, backbone: r3m, task: can}
    report: {paper: [main]}       # hints for bench/report.py

Nothing here imports torch or the experiment code.
"""

from __future__ import annotations

import copy
import hashlib
import itertools
import json
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

__all__ = [
    "GridError",
    "Grid",
    "Run",
    "REPO_ROOT",
    "canonical_json",
    "config_hash",
    "dotted_paths",
    "deep_merge",
    "distinct_runs",
    "expand_grid",
    "find_grid_file",
    "get_path",
    "load_grid",
    "matches",
    "parse_filters",
    "run_id",
    "set_path",
    "with_where",
]

REPO_ROOT = Path(__file__).resolve().parents[3]
GRID_KEYS = {"name", "description", "extends", "base", "axes", "include", "exclude", "report"}
ID_FIELDS = ("task", "method", "backbone", "num_demos", "seed")
#: run-config keys that say where a run executes, not what it computes: left out of its hash
#: (so its id), and open to ``bench/run.py`` overrides such as ``--device``
WHERE_KEYS = ("device",)
_MISSING = object()
_UNSET = object()  # get_path's answer for a key a config does not set (``_MISSING`` means: raise)


class GridError(ValueError):
    """A grid file or run config is malformed; the message names the key."""


@dataclass(frozen=True)
class Run:
    """One expanded run: its resolved config and the id derived from it."""

    config: dict
    id: str
    hash: str


@dataclass
class Grid:
    name: str
    source: Path | None
    runs: list[Run]
    description: str = ""
    report: dict = field(default_factory=dict)


# ---------------------------------------------------------------- dict helpers


def deep_merge(base: dict, over: dict) -> dict:
    """A new dict: ``over`` merged into ``base``; nested mappings merge, the rest replace."""
    out = copy.deepcopy(base)
    for key, value in over.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = deep_merge(out[key], value)
        else:
            out[key] = copy.deepcopy(value)
    return out


def get_path(cfg: dict, path: str, default=_MISSING):
    node = cfg
    for part in path.split("."):
        if not isinstance(node, dict) or part not in node:
            if default is _MISSING:
                raise KeyError(path)
            return default
        node = node[part]
    return node


def set_path(cfg: dict, path: str, value, merge: bool = False) -> None:
    """Set (or, with ``merge`` and a mapping value, merge) ``value`` at a dotted path."""
    parts = path.split(".")
    node = cfg
    for part in parts[:-1]:
        child = node.get(part)
        if child is None:
            child = node[part] = {}
        elif not isinstance(child, dict):
            raise GridError(f"{path}: {part!r} holds {type(child).__name__}, not a mapping")
        node = child
    last = parts[-1]
    if merge and isinstance(value, dict) and isinstance(node.get(last), dict):
        node[last] = deep_merge(node[last], value)
    else:
        node[last] = copy.deepcopy(value)


def apply_overrides(cfg: dict, overrides: dict, where: str) -> dict:
    """Apply an override mapping whose keys may be dotted paths; mappings merge."""
    out = copy.deepcopy(cfg)
    for key, value in overrides.items():
        if not isinstance(key, str) or not key:
            raise GridError(f"{where}: keys must be non-empty strings, got {key!r}")
        if key.startswith("_"):
            if not isinstance(value, dict):
                raise GridError(f"{where}.{key}: a root override must be a mapping")
            out = apply_overrides(out, value, f"{where}.{key}")
        else:
            set_path(out, key, value, merge=True)
    return out


def _same(a, b) -> bool:
    if isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)):
        if all(isinstance(x, str) for x in [*a, *b]):
            return sorted(a) == sorted(b)  # term subsets: order does not matter
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    if isinstance(a, bool) or isinstance(b, bool):
        return a is b
    return a == b


def dotted_paths(cfg: dict, prefix: str = "") -> dict:
    """A run config as ``{"train.steps": 8000, ...}``: every leaf under its dotted path."""
    out = {}
    for k, v in cfg.items():
        if isinstance(v, dict) and v:
            out.update(dotted_paths(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


def _flatten(d: dict, prefix: str = "") -> dict:
    out = {}
    for key, value in d.items():
        path = f"{prefix}{key}"
        if isinstance(value, dict) and value and not key.startswith("_"):
            out.update(_flatten(value, path + "."))
        elif isinstance(value, dict) and key.startswith("_"):
            out.update(_flatten(value, prefix))
        else:
            out[path] = value
    return out


def matches(cfg: dict, pattern: dict) -> bool:
    """True when every (dotted or nested) key of ``pattern`` matches ``cfg``.

    A list pattern value matches when the config value equals the list itself (e.g. a
    term subset) or any one of its elements.
    """
    for path, want in _flatten(pattern).items():
        have = get_path(cfg, path, default=_UNSET)
        if have is _UNSET:
            return False
        if _same(have, want):
            continue
        if isinstance(want, list) and any(_same(have, w) for w in want):
            continue
        return False
    return True


# ---------------------------------------------------------------- ids


def canonical_json(cfg: Any) -> str:
    return json.dumps(cfg, sort_keys=True, separators=(",", ":"), default=str)


def config_hash(cfg: dict) -> str:
    """The hash of what a run computes: ``cfg`` without its :data:`WHERE_KEYS`."""
    what = {k: v for k, v in cfg.items() if k not in WHERE_KEYS}
    return hashlib.sha256(canonical_json(what).encode()).hexdigest()


def with_where(runs: list[Run], **where) -> list[Run]:
    """``runs`` with :data:`WHERE_KEYS` entries set (e.g. ``device="cuda"``); ids and hashes unchanged."""
    unknown = sorted(set(where) - set(WHERE_KEYS))
    if unknown:
        raise GridError(f"{unknown[0]!r} is part of what a run computes; only {list(WHERE_KEYS)} can be overridden")
    return [Run(config={**r.config, **where}, id=r.id, hash=r.hash) for r in runs]


def _slug(value) -> str:
    text = str(value).lower()
    text = re.sub(r"[^a-z0-9.]+", "_", text).strip("_")
    return text or "x"


def run_id(cfg: dict) -> str:
    """``task-method-backbone-nN-sS-<hash8>``: readable, and unique per full config."""
    missing = [k for k in ID_FIELDS if k not in cfg]
    if missing:
        raise GridError(f"run config lacks {missing[0]!r} (needed for the run id)")
    prefix = "-".join(
        [
            _slug(cfg["task"]),
            _slug(cfg["method"]),
            _slug(cfg["backbone"]),
            f"n{_slug(cfg['num_demos'])}",
            f"s{_slug(cfg['seed'])}",
        ]
    )
    return f"{prefix}-{config_hash(cfg)[:8]}"


# ---------------------------------------------------------------- loading


def find_grid_file(name_or_path: str | Path, search: list[Path] | None = None) -> Path:
    """A path to a grid file, or a grid name looked up in ``configs/grids/``."""
    p = Path(name_or_path)
    if p.suffix in (".yaml", ".yml") and p.exists():
        return p
    roots = search or [Path.cwd() / "configs" / "grids", REPO_ROOT / "configs" / "grids"]
    for root in roots:
        for suffix in (".yaml", ".yml"):
            cand = root / f"{name_or_path}{suffix}"
            if cand.exists():
                return cand
    known = sorted({f.stem for r in roots if r.is_dir() for f in r.glob("*.y*ml")})
    raise GridError(f"no grid {str(name_or_path)!r}; known grids: {known}")


def _read_yaml(path: Path) -> dict:
    try:
        data = yaml.safe_load(path.read_text())
    except yaml.YAMLError as e:
        raise GridError(f"{path}: not valid YAML: {e}") from e
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise GridError(f"{path}: the top level must be a mapping")
    return data


def _resolve_extends(entry: str, grid_file: Path | None) -> Path:
    cands = []
    p = Path(entry)
    if p.is_absolute():
        cands.append(p)
    else:
        if grid_file is not None:
            cands += [grid_file.parent / p, grid_file.parent.parent / p]
        for configs in (Path.cwd() / "configs", REPO_ROOT / "configs"):
            cands += [configs / p, configs / "grids" / p]
    cands = list(dict.fromkeys(cands))
    for c in cands:
        for cand in (c, c.with_name(c.name + ".yaml")):
            if cand.is_file():
                return cand
    raise GridError(f"extends: cannot find {entry!r} (looked in {[str(c) for c in cands]})")


def _expand_axes(base: dict, axes, where: str) -> list[dict]:
    if axes is None:
        return [base]
    if not isinstance(axes, dict):
        raise GridError(f"{where}: axes must be a mapping of path -> list of values")
    names, value_lists = [], []
    for key, values in axes.items():
        if not isinstance(values, list) or not values:
            raise GridError(f"{where}.{key}: an axis needs a non-empty list of values")
        if str(key).startswith("_") and not all(isinstance(v, dict) for v in values):
            raise GridError(f"{where}.{key}: values of a root axis must be mappings")
        names.append(str(key))
        value_lists.append(values)
    out = []
    for combo in itertools.product(*value_lists):
        cfg = base
        for key, value in zip(names, combo):
            if key.startswith("_"):
                cfg = apply_overrides(cfg, value, f"{where}.{key}")
            else:
                cfg = copy.deepcopy(cfg)
                set_path(cfg, key, value, merge=True)
        out.append(cfg)
    return out


def _resolved_base(data: dict, source: Path | None, name: str, chain: tuple) -> dict:
    """``extends`` (run-config files, or grid files whose resolved base is taken), then ``base``."""
    base: dict = {}
    extends = data.get("extends") or []
    if isinstance(extends, str):
        extends = [extends]
    for entry in extends:
        path = _resolve_extends(entry, source).resolve()
        if path in chain:
            raise GridError(f"extends: cycle through {path}")
        part = _read_yaml(path)
        if "base" in part or "extends" in part or "axes" in part:  # another grid file
            part = _resolved_base(part, path, path.stem, (*chain, path))
        base = deep_merge(base, part)
    own_base = data.get("base") or {}
    if not isinstance(own_base, dict):
        raise GridError(f"{name}: base must be a mapping")
    return apply_overrides(base, own_base, "base")


def expand_grid(data: dict, name: str, source: Path | None = None) -> Grid:
    """Expand a parsed grid mapping into runs (deduplicated, in a stable order)."""
    unknown = sorted(set(data) - GRID_KEYS)
    if unknown:
        raise GridError(f"{name}: unknown grid key {unknown[0]!r}; expected {sorted(GRID_KEYS)}")
    base = _resolved_base(data, source, name, ())

    configs = _expand_axes(base, data.get("axes"), "axes")
    for i, inc in enumerate(data.get("include") or []):
        if not isinstance(inc, dict):
            raise GridError(f"include[{i}]: must be a mapping")
        inc = dict(inc)
        sub_axes = inc.pop("axes", None)
        configs += _expand_axes(apply_overrides(base, inc, f"include[{i}]"), sub_axes, f"include[{i}].axes")
    excludes = data.get("exclude") or []
    for i, ex in enumerate(excludes):
        if not isinstance(ex, dict) or not ex:
            raise GridError(f"exclude[{i}]: must be a non-empty mapping")
    configs = [c for c in configs if not any(matches(c, ex) for ex in excludes)]

    runs = distinct_runs(configs)
    report = data.get("report") or {}
    if not isinstance(report, dict):
        raise GridError(f"{name}: report must be a mapping")
    return Grid(
        name=str(data.get("name") or name),
        source=source,
        runs=runs,
        description=str(data.get("description") or ""),
        report=report,
    )


def distinct_runs(configs: list[dict]) -> list[Run]:
    """One :class:`Run` per distinct config (by :func:`config_hash`), in first-seen order."""
    runs: dict[str, Run] = {}
    for cfg in configs:
        h = config_hash(cfg)
        if h not in runs:
            runs[h] = Run(config=cfg, id=run_id(cfg), hash=h)
    return list(runs.values())


def load_grid(name_or_path: str | Path) -> Grid:
    path = find_grid_file(name_or_path)
    return expand_grid(_read_yaml(path), name=path.stem, source=path)


# ---------------------------------------------------------------- filters


def parse_filters(items: list[str] | None) -> dict[str, list]:
    """``["method=gap", "num_demos=15", "num_demos=30"]`` -> {path: [accepted values]}.

    Values are parsed as YAML (``15`` is an int, ``[center,div]`` a list). Repeating a
    key accepts any of its values; different keys must all match.
    """
    out: dict[str, list] = {}
    for item in items or []:
        key, sep, raw = item.partition("=")
        if not sep or not key.strip():
            raise GridError(f"--only expects key=value, got {item!r}")
        out.setdefault(key.strip(), []).append(yaml.safe_load(raw) if raw.strip() else raw)
    return out


def filter_runs(runs: list[Run], filters: dict[str, list]) -> list[Run]:
    """The runs whose config sets every filtered key to one of its values. Keys are read from
    the configs as the grid file writes them: a run that leaves a key to its default does
    not set it, so it does not match."""

    def ok(run: Run) -> bool:
        for path, wanted in filters.items():
            have = get_path(run.config, path, default=_UNSET)
            if have is _UNSET or not any(_same(have, w) for w in wanted):
                return False
        return True

    return [r for r in runs if ok(r)]


def keys_no_run_sets(runs: list[Run], filters: dict[str, list]) -> list[str]:
    """The filtered keys that no run's config sets (a typo, or a key left to its default)."""
    return [path for path in filters if all(get_path(r.config, path, default=_UNSET) is _UNSET for r in runs)]

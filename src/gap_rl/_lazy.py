"""Package exports loaded on first use.

``gap_rl.data`` and ``gap_rl.objectives`` re-export names from submodules that import
PyTorch, TensorDict and TorchRL (several seconds). Loading those only when a name is asked
for keeps their light submodules (the config's constants: :mod:`gap_rl.data._common`,
:mod:`gap_rl.objectives.gap_defaults`) cheap to import, so a command's ``--help`` or
argument error comes back at once.
"""

from __future__ import annotations

import importlib
import sys
from collections.abc import Callable, Mapping


def lazy_exports(package: str, owners: Mapping[str, str]) -> tuple[Callable[[str], object], Callable[[], list[str]]]:
    """``(__getattr__, __dir__)`` for ``package``, exporting each name of ``owners`` from the
    submodule it maps to (``{"DemoWriter": "hdf5_writer"}``). A name once loaded is kept in the
    package, so later lookups are ordinary attribute reads."""

    def __getattr__(name: str) -> object:
        owner = owners.get(name)
        if owner is None:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        value = getattr(importlib.import_module(f"{package}.{owner}"), name)
        setattr(sys.modules[package], name, value)
        return value

    def __dir__() -> list[str]:
        return sorted(set(vars(sys.modules[package])) | set(owners))

    return __getattr__, __dir__

"""One vector instruction set on every CPU, so that a run's numbers repeat across hosts.

PyTorch's own kernels (ATen), oneDNN (convolutions) and MKL (matrix products) each choose
their code path from the CPU they find; the AVX-512 and AVX2 paths round differently in the
last bits, and thousands of training steps grow that into other weights and other episodes.
Measured on this project's machines: the default grid's Lift GAP adapter (3,000 steps, the
same demos bit for bit) came out with other weights on an AVX-512 host than on the AVX2
hosts that trained the recorded runs; the same AVX-512 host, pinned to AVX2 with
:data:`PINNED_ENV`, reproduced the AVX2 hosts' weights exactly.

So the commands that produce results (``bench/run.py``, ``bench/more_episodes.py``,
``bench/stage_eval.py``, ``bench/placement_probe.py``, ``bench/action_precision.py``, the
``gap-*`` programs, which :mod:`gap_rl.cli` pins as it is imported) call :func:`pin_cpu_isa`
before PyTorch runs anything, and each result records :func:`cpu_numerics`.
``GAP_RL_CPU_ISA=native`` opts out (each host's fastest path; results
then repeat only on the same kind of CPU). A variable of :data:`PINNED_ENV` the user set
already is left as it is. GPU kernels are not affected.
"""

from __future__ import annotations

import os
import sys
import warnings
from collections.abc import MutableMapping

ISA_SWITCH = "GAP_RL_CPU_ISA"
ISA_CHOICES = ("avx2", "native")
# what each library reads, once, at its first operation
PINNED_ENV = {"ATEN_CPU_CAPABILITY": "avx2", "ONEDNN_MAX_CPU_ISA": "AVX2", "MKL_ENABLE_INSTRUCTIONS": "AVX2"}
# capabilities torch.backends.cpu.get_cpu_capability() may report that are wider than AVX2
_WIDER_THAN_AVX2 = ("AVX512",)


class CpuIsaError(ValueError):
    """``GAP_RL_CPU_ISA`` holds a value other than :data:`ISA_CHOICES`."""


def pin_cpu_isa(environ: MutableMapping[str, str] | None = None) -> dict:
    """Set :data:`PINNED_ENV` in ``environ`` (default: this process's environment, which the
    processes it starts inherit) unless ``GAP_RL_CPU_ISA=native``; returns
    :func:`cpu_isa_env`. Warns when PyTorch in this process already chose a wider path (the
    pin came after its first operation: it holds for the processes started from now on, and
    :func:`cpu_numerics` records what this one uses); :class:`CpuIsaError` for an unknown
    ``GAP_RL_CPU_ISA``."""
    env = os.environ if environ is None else environ
    choice = env.get(ISA_SWITCH, "avx2")
    if choice not in ISA_CHOICES:
        raise CpuIsaError(f"{ISA_SWITCH}={choice!r}: expected 'avx2' (the default: the same numbers on every "
                         "x86 host) or 'native' (each host's fastest instructions)")
    if choice == "native":
        return cpu_isa_env(env)
    for key, value in PINNED_ENV.items():
        env.setdefault(key, value)
    torch = sys.modules.get("torch")
    if environ is None and torch is not None and env["ATEN_CPU_CAPABILITY"].lower() == "avx2":
        chosen = torch.backends.cpu.get_cpu_capability()
        if chosen in _WIDER_THAN_AVX2:
            warnings.warn(f"PyTorch already dispatches to {chosen} in this process: the AVX2 pin holds for the "
                          "processes it starts, not for itself (call pin_cpu_isa() before PyTorch's first "
                          "operation, or set ATEN_CPU_CAPABILITY=avx2 in the environment)", stacklevel=2)
    return cpu_isa_env(env)


def cpu_isa_env(environ: MutableMapping[str, str] | None = None) -> dict:
    """The switch and the variables of :data:`PINNED_ENV` as ``environ`` has them (``None``: unset)."""
    env = os.environ if environ is None else environ
    return {key: env.get(key) for key in (ISA_SWITCH, *PINNED_ENV)}


def cpu_numerics() -> dict:
    """What a result records: ``{"capability": ..., "env": cpu_isa_env()}``, the capability
    being the instruction set PyTorch's kernels use here (``None`` where PyTorch is not loaded)."""
    torch = sys.modules.get("torch")
    return {"capability": torch.backends.cpu.get_cpu_capability() if torch is not None else None,
            "env": cpu_isa_env()}

"""The command-line programs, one module each.

| command        | module                   | also runs as                 |
|----------------|--------------------------|------------------------------|
| ``gap-collect``  | :mod:`gap_rl.cli.collect`  | ``python -m gap_rl.collect``  |
| ``gap-pretrain`` | :mod:`gap_rl.cli.pretrain` | ``python -m gap_rl.pretrain`` |
| ``gap-train``    | :mod:`gap_rl.cli.train`    | ``python -m gap_rl.train``    |
| ``gap-evaluate`` | :mod:`gap_rl.cli.evaluate` | ``python -m gap_rl.evaluate`` |
| ``gap-viz``      | :mod:`gap_rl.cli.viz`      | ``python -m gap_rl.viz``      |

Each module has ``main(argv=None) -> int`` (the exit status) and keeps its imports of
torch, simulators and models inside ``main`` where it can, so ``--help`` is quick. The
work itself lives in the library (:mod:`gap_rl.data.collection`, :mod:`gap_rl.loops`,
:mod:`gap_rl.viz`); the ``gap-*`` names are ``[project.scripts]`` in pyproject.toml.

Importing this package pins the CPU instruction set (:mod:`gap_rl.numerics`): the programs'
modules import tensordict and torchrl, whose imports run PyTorch's first operation, after
which a pin no longer holds for the process itself. Each program that produces results
pins again in ``main``: that reports a bad ``GAP_RL_CPU_ISA`` as the user's error and warns
where PyTorch had chosen its kernels before this package was imported.
"""

import os

from gap_rl.numerics import CpuIsaError, pin_cpu_isa

try:
    pin_cpu_isa(os.environ)  # given the environment, it only sets it: main() warns if PyTorch chose already
except CpuIsaError:
    pass  # reported by the program's main(), as its error

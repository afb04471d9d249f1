import os
import warnings

from gap_rl.numerics import ISA_SWITCH, PINNED_ENV, pin_cpu_isa

pin_cpu_isa()  # the tests compute as the commands do (gap_rl.numerics), before PyTorch's first operation

import pytest  # noqa: E402
import torch  # noqa: E402


@pytest.fixture(autouse=True)
def _seed():
    torch.manual_seed(0)


@pytest.fixture(autouse=True)
def _cpu_isa_env_restored(monkeypatch):
    """The commands tests call in-process pin the CPU instruction set in ``os.environ``
    (gap_rl.numerics); each test gets the environment back as it found it."""
    for key in (ISA_SWITCH, *PINNED_ENV):
        if key in os.environ:
            monkeypatch.setenv(key, os.environ[key])
        else:
            monkeypatch.delenv(key, raising=False)


@pytest.fixture
def quiet_random_init():
    """Random-init backbones warn on purpose; tests that build many silence it."""
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*RANDOMLY INITIALISED.*")
        yield

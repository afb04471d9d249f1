import warnings

from gap_rl.numerics import pin_cpu_isa

pin_cpu_isa()  # the tests compute as the commands do (gap_rl.numerics), before PyTorch's first operation

import pytest  # noqa: E402
import torch  # noqa: E402


@pytest.fixture(autouse=True)
def _seed():
    torch.manual_seed(0)


@pytest.fixture
def quiet_random_init():
    """Random-init backbones warn on purpose; tests that build many silence it."""
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*RANDOMLY INITIALISED.*")
        yield

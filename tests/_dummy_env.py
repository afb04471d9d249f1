"""A tiny two-camera TorchRL env for transform tests (no simulator)."""

import torch
from tensordict import TensorDict
from torchrl.data import Binary, Bounded, Composite, Unbounded
from torchrl.envs import EnvBase


class TwoCameraEnv(EnvBase):
    """Random uint8 images from two cameras, a 9-D proprio vector, 7-D actions.

    With ``success_after=n`` the episode succeeds (and terminates) at its n-th step.
    """

    def __init__(self, size: int = 32, cameras=("agentview", "wrist"), success_after: int | None = None):
        super().__init__(device="cpu", batch_size=torch.Size([]))
        self.size = size
        self.cameras = tuple(cameras)
        self.success_after = success_after
        self.t = 0
        pixels = Bounded(0, 255, shape=(size, size, 3), dtype=torch.uint8)
        self.observation_spec = Composite(
            {cam: Composite(pixels=pixels.clone()) for cam in self.cameras},
            observation=Unbounded(shape=(9,), dtype=torch.float32),
        )
        self.action_spec = Bounded(-1.0, 1.0, shape=(7,), dtype=torch.float32)
        self.reward_spec = Unbounded(shape=(1,), dtype=torch.float32)
        if success_after is not None:
            self.observation_spec["success"] = Binary(n=1, shape=(1,), dtype=torch.bool)

    def _obs(self) -> TensorDict:
        # explicit devices: the device tests run stages under torch.set_default_device("meta")
        images = {
            cam: {"pixels": torch.randint(0, 256, (self.size, self.size, 3), dtype=torch.uint8, generator=self.rng,
                                          device="cpu")}
            for cam in self.cameras
        }
        return TensorDict({**images, "observation": torch.randn(9, generator=self.rng, device="cpu")},
                          batch_size=[], device="cpu")

    def _reset(self, tensordict=None):
        self.t = 0
        out = self._obs()
        if self.success_after is not None:
            out["success"] = torch.zeros(1, dtype=torch.bool)
        return out

    def _step(self, tensordict):
        self.t += 1
        out = self._obs()
        success = self.success_after is not None and self.t >= self.success_after
        out["reward"] = torch.full((1,), float(success))
        out["done"] = torch.full((1,), success)
        out["terminated"] = torch.full((1,), success)
        if self.success_after is not None:
            out["success"] = torch.full((1,), success)
        return out

    def _set_seed(self, seed):
        self.rng = torch.Generator().manual_seed(seed if seed is not None else 0)

    def set_seed(self, seed=None, static_seed=False):
        # as SimTaskEnv: consecutive seeds for the envs of a batched env
        self._set_seed(seed)
        return seed if seed is None or static_seed else seed + 1

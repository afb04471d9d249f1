"""Compile robosuite's numba kernels into the persistent NUMBA_CACHE_DIR once, at set-up.

With a cold numba cache robosuite renders wrong frames (agent view equal to the wrist
view, objects missing from the segmentation) in the process that compiles. The cache is
keyed by source path, so every new virtual environment starts cold: the Makefile runs
this right after installing, and later processes find the kernels compiled.
"""

import os
import sys
import warnings

if not os.environ.get("NUMBA_CACHE_DIR"):
    sys.exit("warm_numba_cache: set NUMBA_CACHE_DIR (the Makefile exports it)")
warnings.filterwarnings("ignore")

import torch  # noqa: E402

from gap_rl.envs import make_env  # noqa: E402

for task in ("lift", "tool_hang"):
    env = make_env(task, image_size=32, masks=True, check_frames=False)
    env.set_seed(0)
    td = env.reset()
    for _ in range(3):
        td["action"] = torch.zeros(env.action_spec.shape)
        td = env.step(td)["next"]
    env.close()
print(f"numba cache warmed in {os.environ['NUMBA_CACHE_DIR']}")

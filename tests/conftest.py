import os

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("RL_WARNINGS", "0")

import torch  # noqa: E402

# The tests use small networks: one intra-op thread is as fast, and it does not spin against
# the recipe subprocesses some tests start on the same two cores.
torch.set_num_threads(1)

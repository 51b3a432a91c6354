"""Robustness sweeps and trajectory collection for trained policies (paper section 5).

:func:`robustness_sweep` runs a deterministic policy under each level of a perturbation (the
sweeps of each suite in :data:`torchrl_mtc.envs.ENV_SUITES`), the episodes batched through a
``SerialEnv`` or ``ParallelEnv`` with the perturbation transforms inside each sub-env;
:func:`collect_trajectories` records the state-action trajectories measured by
:mod:`torchrl_mtc.metrics`. :func:`run_episodes` is the one evaluation loop, used by training
too. :func:`evaluate_policy` runs the whole protocol on any TorchRL policy and writes the files
of ``recipes/evaluate.py``.
"""

from torchrl_mtc.evaluation.evaluate import (
    LABEL_KEYS,
    ROBUSTNESS_COLUMNS,
    check_observation,
    evaluate_policy,
)
from torchrl_mtc.evaluation.robustness import robustness_sweep
from torchrl_mtc.evaluation.rollout import Episodes, make_batched_env, run_episodes
from torchrl_mtc.evaluation.trajectories import Trajectories, collect_trajectories
from torchrl_mtc.evaluation.video import MujocoFrames, read_video_frames, record_episode

__all__ = [
    "LABEL_KEYS",
    "ROBUSTNESS_COLUMNS",
    "Episodes",
    "MujocoFrames",
    "Trajectories",
    "check_observation",
    "collect_trajectories",
    "evaluate_policy",
    "make_batched_env",
    "read_video_frames",
    "record_episode",
    "robustness_sweep",
    "run_episodes",
]

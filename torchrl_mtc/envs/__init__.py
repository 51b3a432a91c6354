"""Environments and perturbation transforms for robustness evaluation (paper section 5).

The transforms work on any TorchRL env simulated by MuJoCo (``DMControlEnv``,
gymnasium MuJoCo envs through ``GymEnv``, Meta-World v3 through
``GymWrapper``), alone or inside the workers of ``SerialEnv`` / ``ParallelEnv``.
"""

from torchrl_mtc.envs._mujoco import find_mujoco_model
from torchrl_mtc.envs.action_noise import ActionNoise
from torchrl_mtc.envs.distractors import SpuriousDistractors
from torchrl_mtc.envs.factory import apply_perturbations, make_dmc_env, make_gym_env
from torchrl_mtc.envs.metaworld import MetaWorldEnv, make_metaworld_env, metaworld_task_names
from torchrl_mtc.envs.observation_noise import ObservationNoise
from torchrl_mtc.envs.physics_scaling import (
    ActuatorGearScaling,
    DampingScaling,
    FrictionScaling,
    MassScaling,
    PhysicsScaling,
)

__all__ = [
    "ActionNoise",
    "ActuatorGearScaling",
    "DampingScaling",
    "FrictionScaling",
    "MassScaling",
    "MetaWorldEnv",
    "ObservationNoise",
    "PhysicsScaling",
    "SpuriousDistractors",
    "apply_perturbations",
    "find_mujoco_model",
    "make_dmc_env",
    "make_gym_env",
    "make_metaworld_env",
    "metaworld_task_names",
]

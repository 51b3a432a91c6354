"""Environments, their suites, and perturbation transforms for robustness evaluation (paper section 5).

Besides the paper's perturbations, the Real-World RL suite's (Dulac-Arnold et al., 2020):
delays, dropped, stuck and repeated values, and physics that change during an episode.

The transforms work on any TorchRL env simulated by MuJoCo (``DMControlEnv``,
gymnasium MuJoCo envs through ``GymEnv``, Meta-World v3 through
``GymWrapper``), alone or inside the workers of ``SerialEnv`` / ``ParallelEnv``.
"""

from torchrl_mtc.envs._mujoco import find_mujoco_model
from torchrl_mtc.envs.action_noise import ActionNoise
from torchrl_mtc.envs.corruption import (
    DroppedActions,
    DroppedObservations,
    RepeatedActions,
    StuckActions,
    StuckObservations,
)
from torchrl_mtc.envs.delays import ActionDelay, ObservationDelay
from torchrl_mtc.envs.distractors import SpuriousDistractors
from torchrl_mtc.envs.factory import (
    apply_perturbations,
    concatenated_observation_keys,
    make_dmc_env,
    make_gym_env,
    perturbation_transforms,
)
from torchrl_mtc.envs.metaworld import (
    MetaWorldEnv,
    MetaWorldSuccessReader,
    make_metaworld_env,
    metaworld_task_names,
)
from torchrl_mtc.envs.observation_noise import ObservationNoise
from torchrl_mtc.envs.perturbation import PERTURBATION_TABLE, Perturbation
from torchrl_mtc.envs.physics_scaling import (
    ActuatorGearScaling,
    DampingScaling,
    FrictionScaling,
    MassScaling,
    PhysicsScaling,
)
from torchrl_mtc.envs.scheduled_physics import (
    ScheduledDampingScaling,
    ScheduledFrictionScaling,
    ScheduledMassScaling,
    ScheduledPhysicsScaling,
)
from torchrl_mtc.envs.suites import ENV_SUITES, SUCCESS_KEY, EnvSuite, env_suite, make_env
from torchrl_mtc.envs.sweeps import (
    METAWORLD_SWEEPS,
    PAPER_SWEEPS,
    RWRL_SWEEPS,
    SWEEPS,
    PerturbationSweep,
)

__all__ = [
    "ENV_SUITES",
    "METAWORLD_SWEEPS",
    "PAPER_SWEEPS",
    "PERTURBATION_TABLE",
    "RWRL_SWEEPS",
    "SUCCESS_KEY",
    "SWEEPS",
    "ActionDelay",
    "ActionNoise",
    "ActuatorGearScaling",
    "DampingScaling",
    "DroppedActions",
    "DroppedObservations",
    "FrictionScaling",
    "MassScaling",
    "EnvSuite",
    "MetaWorldEnv",
    "MetaWorldSuccessReader",
    "ObservationDelay",
    "ObservationNoise",
    "Perturbation",
    "PerturbationSweep",
    "PhysicsScaling",
    "RepeatedActions",
    "ScheduledDampingScaling",
    "ScheduledFrictionScaling",
    "ScheduledMassScaling",
    "ScheduledPhysicsScaling",
    "SpuriousDistractors",
    "StuckActions",
    "StuckObservations",
    "apply_perturbations",
    "concatenated_observation_keys",
    "env_suite",
    "find_mujoco_model",
    "make_dmc_env",
    "make_env",
    "make_gym_env",
    "make_metaworld_env",
    "metaworld_task_names",
    "perturbation_transforms",
]

"""Locating the simulator behind a TorchRL env: its MuJoCo model and its numpy RNG."""

from __future__ import annotations

from typing import Any

import numpy as np
from torchrl.envs import EnvBase, TransformedEnv
from torchrl.envs.batched_envs import BatchedEnvBase

_SUPPORTED = (
    "dm_control's DMControlEnv / DMControlWrapper, or a gymnasium MuJoCo env "
    "(e.g. HalfCheetah-v5, Meta-World v3) through GymEnv / GymWrapper"
)


def simulator_env(env: EnvBase) -> Any:
    """Returns the library-side environment a TorchRL env wraps (``base_env._env``).

    :class:`~torchrl.envs.TransformedEnv` layers are unwrapped first. Batched envs
    are refused: their simulators live in the workers, so per-simulator
    transforms belong inside each worker's env.

    Raises:
        TypeError: for a batched env, or an env that wraps no library env.
    """
    while isinstance(env, TransformedEnv):
        env = env.base_env
    if isinstance(env, BatchedEnvBase):
        raise TypeError(
            f"{type(env).__name__} runs several simulators; put the transform inside "
            "each worker instead, e.g. ParallelEnv(n, lambda: TransformedEnv(make_env(), "
            "transform))."
        )
    simulator = getattr(env, "_env", None)
    if simulator is None:
        raise TypeError(f"{type(env).__name__} wraps no simulator; expected {_SUPPORTED}.")
    return simulator


def find_mujoco_model(env: EnvBase) -> Any:
    """Returns the :class:`mujoco.MjModel` that simulates ``env``.

    Works on dm_control envs (``physics.model``, with or without the pixels
    wrapper) and gymnasium MuJoCo envs (``unwrapped.model``), including when
    wrapped in :class:`~torchrl.envs.TransformedEnv`. Arrays of the returned
    model (``body_mass``, ``geom_friction``, ...) are the simulator's own
    memory: writing into them changes the dynamics.

    Raises:
        TypeError: when ``env`` is not simulated by MuJoCo (e.g. ``Pendulum-v1``)
            or is a batched env.

    Examples:
        >>> from torchrl.envs import DMControlEnv
        >>> model = find_mujoco_model(DMControlEnv("finger", "spin"))
        >>> [model.body(i).name for i in range(model.nbody)]
        ['world', 'proximal', 'distal', 'spinner']
    """
    import mujoco

    simulator = simulator_env(env)
    physics = getattr(simulator, "physics", None)
    if physics is not None:
        candidate = getattr(physics.model, "ptr", None)
    else:
        candidate = getattr(getattr(simulator, "unwrapped", simulator), "model", None)
    if not isinstance(candidate, mujoco.MjModel):
        raise TypeError(
            f"{env!r} is not simulated by MuJoCo (found {type(simulator).__name__}, "
            f"which exposes no mujoco.MjModel); expected {_SUPPORTED}."
        )
    return candidate


def find_numpy_rng(env: EnvBase) -> np.random.RandomState | np.random.Generator | None:
    """Returns the numpy RNG the simulator draws its initial states from, if it has one.

    dm_control tasks keep a ``RandomState`` at ``task.random``; gymnasium envs a
    ``Generator`` at ``unwrapped.np_random``. Both libraries replace that object
    when the env is seeded, which is how the perturbation transforms notice a
    new seed. Returns ``None`` for batched envs and unknown simulators.
    """
    try:
        simulator = simulator_env(env)
    except TypeError:
        return None
    task = getattr(simulator, "task", None)
    if task is not None:
        rng = getattr(task, "random", None)
    else:
        rng = getattr(getattr(simulator, "unwrapped", simulator), "np_random", None)
    if isinstance(rng, (np.random.RandomState, np.random.Generator)):
        return rng
    return None

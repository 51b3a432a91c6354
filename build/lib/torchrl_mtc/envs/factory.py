"""Env constructors used by the recipes, and the perturbations built from plain values."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace
from typing import Any

import torch
from tensordict import NestedKey, unravel_key
from torchrl.envs import (
    CatTensors,
    Compose,
    DMControlEnv,
    DoubleToFloat,
    EnvBase,
    FlattenObservation,
    GymEnv,
    Transform,
    TransformedEnv,
)

from torchrl_mtc.envs._observation_keys import _leaf_transforms
from torchrl_mtc.envs._validation import check_dmc_task
from torchrl_mtc.envs.perturbation import Perturbation


def make_dmc_env(
    domain: str,
    task: str,
    seed: int = 0,
    from_pixels: bool = False,
    *,
    image_size: int = 84,
    camera_id: int = 0,
    frame_skip: int = 1,
    device: torch.device | str = "cpu",
    observation_keys: Sequence[str] | None = None,
) -> TransformedEnv:
    """Builds a DeepMind Control Suite task with flat float32 observations.

    States: the task's observation entries are flattened (manipulator's
    ``arm_pos`` is ``[8, 2]``) and concatenated, in dm_control's order or in
    ``observation_keys``' order, into one float32 ``"observation"`` vector
    (:func:`concatenated_observation_keys` reads the order back). Pixels: a uint8
    ``"pixels"`` entry of shape ``[3, image_size, image_size]`` rendered from
    ``camera_id`` once per agent step (it is :func:`~torchrl_mtc.envs.pixels.make_dmc_pixel_env`
    with one frame and ``frame_skip`` as the action repeat).
    Rewards and actions are float32 either way.

    Args:
        domain: dm_control domain, e.g. ``"finger"``.
        task: task of that domain, e.g. ``"spin"``.
        seed: seed of the task's RNG (initial states).
        from_pixels: observe rendered images instead of states.
        image_size: height and width of rendered images.
        camera_id: camera rendering the images.
        frame_skip: action repeat.
        device: device of the TorchRL env.
        observation_keys: the task's observation entries in the order to concatenate them;
            ``None``: dm_control's order. TorchRL's ``CatTensors`` sorts its keys by default, so
            a policy trained behind one takes ``sorted(...)`` of the entries.

    Raises:
        ValueError: for an unknown ``(domain, task)`` (the message lists the valid ones), or
            ``observation_keys`` that are not the task's entries, each once.

    Examples:
        >>> env = make_dmc_env("finger", "spin", seed=0)
        >>> env.observation_spec["observation"].shape, env.observation_spec["observation"].dtype
        (torch.Size([9]), torch.float32)
        >>> concatenated_observation_keys(env)
        ('position', 'velocity', 'touch')
        >>> env = make_dmc_env("finger", "spin", observation_keys=["touch", "position", "velocity"])
        >>> concatenated_observation_keys(env)
        ('touch', 'position', 'velocity')
    """
    if from_pixels and observation_keys is not None:
        raise ValueError(
            f"observation_keys={list(observation_keys)} orders state entries; a pixel env observes "
            "'pixels' alone."
        )
    if from_pixels:
        from torchrl_mtc.envs.pixels import make_dmc_pixel_env  # imports dm_control

        pixel_env = make_dmc_pixel_env(
            domain, task, seed, frame_stack=1, action_repeat=frame_skip, image_size=image_size, camera_id=camera_id
        )
        return pixel_env.to(device)
    check_dmc_task(domain, task)
    env = DMControlEnv(domain, task, frame_skip=frame_skip, device=device)
    env.set_seed(seed)
    return TransformedEnv(env, Compose(*_flat_observation(env, observation_keys, f"{domain} {task}"), DoubleToFloat()))


def _flat_observation(env: DMControlEnv, observation_keys: Sequence[str] | None, name: str) -> list[Transform]:
    """The transforms that concatenate ``env``'s entries, in ``observation_keys``' order
    (dm_control's where None), into one ``"observation"`` vector."""
    entries = list(env.observation_spec.keys())
    if observation_keys is None:
        observation_keys = entries
    elif sorted(observation_keys) != sorted(entries):
        raise ValueError(
            f"observation_keys={list(observation_keys)} is not an order of the entries of {name}: {entries}, each once."
        )
    # CatTensors joins entries of one rank: multi-dimensional entries are flattened first.
    transforms: list[Transform] = [
        FlattenObservation(-len(spec.shape), -1, in_keys=[key])
        for key, spec in env.observation_spec.items()
        if len(spec.shape) > 1
    ]
    return [*transforms, CatTensors(list(observation_keys), out_key="observation", sort=False, unsqueeze_if_oor=True)]


def concatenated_observation_keys(
    env: EnvBase, observation_key: NestedKey = "observation"
) -> tuple[NestedKey, ...] | None:
    """The entries that a ``CatTensors`` of ``env`` concatenates into ``observation_key``, in order.

    Two envs observing the same state in another order give a policy other inputs of the same
    shape; comparing these keys tells them apart. ``None`` when no transform of ``env`` (nor of
    the transformed envs it wraps) concatenates ``observation_key``: an env observing one entry,
    or a batched env, whose workers' transforms are out of reach.
    """
    observation_key = unravel_key(observation_key)
    while isinstance(env, TransformedEnv):
        for transform in _leaf_transforms(env.transform):
            if isinstance(transform, CatTensors) and transform.out_keys == [observation_key]:
                return tuple(transform.in_keys)
        env = env.base_env
    return None


def make_gym_env(
    env_id: str,
    seed: int = 0,
    *,
    frame_skip: int = 1,
    device: torch.device | str = "cpu",
) -> TransformedEnv:
    """Builds a gymnasium env (e.g. ``"HalfCheetah-v5"``) with float32 observations and actions.

    Args:
        env_id: a registered gymnasium id.
        seed: seed of the env's RNG (initial states).
        frame_skip: action repeat.
        device: device of the TorchRL env.

    Raises:
        ValueError: for an unregistered id (the message lists the registered ones).

    Examples:
        >>> env = make_gym_env("HalfCheetah-v5", seed=0)
        >>> env.observation_spec["observation"].dtype
        torch.float32
    """
    import gymnasium as gym

    if env_id not in gym.registry:
        raise ValueError(
            f"Unknown gymnasium id {env_id!r}; registered ids: {sorted(gym.registry)}. "
            "Meta-World tasks: use make_metaworld_env."
        )
    env = GymEnv(env_id, frame_skip=frame_skip, device=device)
    env.set_seed(seed)
    return TransformedEnv(env, DoubleToFloat())


def _with_settings(perturbation: Perturbation | None, settings: dict[str, Any]) -> Perturbation:
    """``perturbation`` (the unperturbed one for ``None``) with ``settings`` replacing its own."""
    if perturbation is not None and not isinstance(perturbation, Perturbation):
        raise TypeError(
            f"perturbation must be a Perturbation or None, got {perturbation!r}; give settings by "
            "keyword, e.g. apply_perturbations(env, obs_noise_std=0.1)."
        )
    return replace(Perturbation() if perturbation is None else perturbation, **settings)


def perturbation_transforms(
    perturbation: Perturbation | None = None, **settings: Any
) -> list[Transform]:
    """The transforms of ``perturbation`` and of the settings given, in the order they apply.

    Building them checks every value, without an env (see :class:`Perturbation`).

    Args:
        perturbation: the perturbation; defaults to the unperturbed one.
        **settings: :class:`Perturbation` settings, which replace those of ``perturbation``.

    Examples:
        >>> [type(t).__name__ for t in perturbation_transforms(obs_noise_std=0.1, mass_scale=2.0)]
        ['MassScaling', 'ObservationNoise']
        >>> [type(t).__name__ for t in perturbation_transforms(obs_delay=3, action_repeated=1)]
        ['ObservationDelay', 'RepeatedActions']
    """
    return _with_settings(perturbation, settings).transforms()


def apply_perturbations(
    env: EnvBase, perturbation: Perturbation | None = None, **settings: Any
) -> TransformedEnv:
    """Appends the transforms of ``perturbation`` and of the settings given to ``env``.

    Args:
        env: the env to perturb; a :class:`~torchrl.envs.TransformedEnv` gets
            the transforms appended in place, any other env is wrapped.
        perturbation: the perturbation; defaults to the unperturbed one.
        **settings: :class:`Perturbation` settings, which replace those of ``perturbation``.

    Returns:
        The perturbed env. On an env with one simulator, ``env.set_seed(s)`` fixes the
        perturbations. On a batched env (a :class:`~torchrl.envs.SerialEnv` or
        :class:`~torchrl.envs.ParallelEnv`, transformed or not) the transforms sit outside
        the workers, out of reach of their simulators' RNGs, and ``env.set_seed`` seeds the
        workers only: each transform draws from a generator seeded when it is built, from
        ``torch.initial_seed()`` and the transform's name, which runs on across episodes
        and calls of ``set_seed``. Two batched envs built with the same
        ``torch.initial_seed()`` (e.g. after the same ``torch.manual_seed``) and rolled out
        alike then draw the same perturbations, whatever seed they are given, and seeding
        an env again does not replay them. To have ``env.set_seed`` fix them, perturb each
        worker's env instead: ``ParallelEnv(n, lambda: apply_perturbations(make(), ...))``.

    Examples:
        >>> env = apply_perturbations(
        ...     make_dmc_env("finger", "spin"), obs_noise_std=0.1, mass_scale=[0.5, 1.5]
        ... )
        >>> [type(t).__name__ for t in env.transform][2:]
        ['MassScaling', 'ObservationNoise']
        >>> env = apply_perturbations(make_dmc_env("finger", "spin"), Perturbation(obs_delay=3))
        >>> [type(t).__name__ for t in env.transform][2:]
        ['ObservationDelay']
    """
    transforms = perturbation_transforms(perturbation, **settings)
    env = env if isinstance(env, TransformedEnv) else TransformedEnv(env)
    for transform in transforms:
        env.append_transform(transform)
    return env

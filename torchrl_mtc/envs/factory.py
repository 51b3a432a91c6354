"""Env constructors used by the recipes, and the perturbations built from plain values."""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Any

import torch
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

from torchrl_mtc.envs._validation import as_std, check_dmc_task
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
from torchrl_mtc.envs.observation_noise import ObservationNoise
from torchrl_mtc.envs.physics_scaling import DampingScaling, FrictionScaling, MassScaling, Scale
from torchrl_mtc.envs.scheduled_physics import (
    ScheduledDampingScaling,
    ScheduledFrictionScaling,
    ScheduledMassScaling,
)

Drift = float | Mapping[str, Any]
"""A random walk's standard deviation per step, or the keywords of a scheduled scaling
(``{"schedule": "sine", "amplitude": 0.3, "period": 100}``)."""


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
) -> TransformedEnv:
    """Builds a DeepMind Control Suite task with flat float32 observations.

    States: the task's observation entries are flattened (manipulator's
    ``arm_pos`` is ``[8, 2]``) and concatenated, in dm_control's order, into one
    float32 ``"observation"`` vector. Pixels: a uint8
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

    Raises:
        ValueError: for an unknown ``(domain, task)`` (the message lists the valid ones).

    Examples:
        >>> env = make_dmc_env("finger", "spin", seed=0)
        >>> env.observation_spec["observation"].shape, env.observation_spec["observation"].dtype
        (torch.Size([9]), torch.float32)
    """
    if from_pixels:
        from torchrl_mtc.envs.pixels import make_dmc_pixel_env  # imports dm_control

        pixel_env = make_dmc_pixel_env(
            domain,
            task,
            seed,
            frame_stack=1,
            action_repeat=frame_skip,
            image_size=image_size,
            camera_id=camera_id,
        )
        return pixel_env.to(device)
    check_dmc_task(domain, task)
    env = DMControlEnv(domain, task, frame_skip=frame_skip, device=device)
    # CatTensors joins entries of one rank: multi-dimensional entries are flattened first.
    transforms: list[Transform] = [
        FlattenObservation(-len(spec.shape), -1, in_keys=[key])
        for key, spec in env.observation_spec.items()
        if len(spec.shape) > 1
    ]
    transforms.append(
        CatTensors(
            list(env.observation_spec.keys()),
            out_key="observation",
            sort=False,
            unsqueeze_if_oor=True,
        )
    )
    env.set_seed(seed)
    return TransformedEnv(env, Compose(*transforms, DoubleToFloat()))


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


def _drift(make: Callable[..., Transform], drift: Drift | None) -> list[Transform]:
    """The scheduled scaling that ``drift`` asks for: none for ``None`` or 0."""
    if isinstance(drift, Mapping):
        return [make(**drift)]
    return [make(std=drift)] if drift else []


def perturbation_transforms(
    obs_noise_std: float | Sequence[float] = 0.0,
    action_noise_std: float | Sequence[float] = 0.0,
    mass_scale: Scale | None = None,
    distractor_dim: int = 0,
    *,
    friction_scale: Scale | None = None,
    damping_scale: Scale | None = None,
    mass_drift: Drift | None = None,
    friction_drift: Drift | None = None,
    damping_drift: Drift | None = None,
    obs_dropped: float = 0.0,
    obs_dropped_duration: int = 1,
    obs_stuck: float = 0.0,
    obs_stuck_duration: int = 1,
    obs_delay: int = 0,
    action_repeated: int = 0,
    action_repeated_probability: float = 1.0,
    action_stuck: float = 0.0,
    action_stuck_duration: int = 1,
    action_dropped: float = 0.0,
    action_dropped_duration: int = 1,
    action_delay: int = 0,
    observation_keys: Sequence[str] | None = None,
    executed_action_key: str | None = None,
) -> list[Transform]:
    """The perturbation transforms that the given plain values ask for, in the order they apply.

    Building them checks every value, without an env: see :func:`apply_perturbations` for the
    arguments and the order.

    Raises:
        ValueError: for a negative or non-finite std, a scale that is not finite and > 0, a
            negative number of distractor dimensions, a probability outside [0, 1], a
            negative delay or number of repeated steps, a duration below 1 (the message names
            the value).
        TypeError: for a value of the wrong kind.

    Examples:
        >>> [type(t).__name__ for t in perturbation_transforms(obs_noise_std=0.1, mass_scale=2.0)]
        ['MassScaling', 'ObservationNoise']
        >>> [type(t).__name__ for t in perturbation_transforms(obs_delay=3, action_repeated=1)]
        ['ObservationDelay', 'RepeatedActions']
    """
    keys = None if observation_keys is None else list(observation_keys)
    transforms: list[Transform] = []
    if mass_scale is not None:
        transforms.append(MassScaling(mass_scale))
    if friction_scale is not None:
        transforms.append(FrictionScaling(friction_scale))
    if damping_scale is not None:
        transforms.append(DampingScaling(damping_scale))
    transforms += _drift(ScheduledMassScaling, mass_drift)
    transforms += _drift(ScheduledFrictionScaling, friction_drift)
    transforms += _drift(ScheduledDampingScaling, damping_drift)
    if as_std(obs_noise_std, "obs_noise_std").any():
        transforms.append(ObservationNoise(obs_noise_std, in_keys=observation_keys))
    if obs_dropped:
        transforms.append(DroppedObservations(obs_dropped, obs_dropped_duration, in_keys=keys))
    if obs_stuck:
        transforms.append(StuckObservations(obs_stuck, obs_stuck_duration, in_keys=keys))
    if obs_delay:
        transforms.append(ObservationDelay(obs_delay, in_keys=keys))
    if distractor_dim:
        transforms.append(SpuriousDistractors(distractor_dim))
    # The action side from the env to the policy: the first one records the executed action.
    actions: list[Transform] = []
    if action_repeated:
        actions.append(RepeatedActions(action_repeated_probability, action_repeated))
    if action_stuck:
        actions.append(StuckActions(action_stuck, action_stuck_duration))
    if action_dropped:
        actions.append(DroppedActions(action_dropped, action_dropped_duration))
    recorder_needed = executed_action_key is not None and not (actions or action_delay)
    if as_std(action_noise_std, "action_noise_std").any() or recorder_needed:
        actions.append(ActionNoise(action_noise_std))
    if action_delay:
        actions.append(ActionDelay(action_delay))
    if actions:
        actions[0].executed_action_key = executed_action_key
    transforms += actions
    return transforms


def apply_perturbations(
    env: EnvBase,
    obs_noise_std: float | Sequence[float] = 0.0,
    action_noise_std: float | Sequence[float] = 0.0,
    mass_scale: Scale | None = None,
    distractor_dim: int = 0,
    *,
    friction_scale: Scale | None = None,
    damping_scale: Scale | None = None,
    mass_drift: Drift | None = None,
    friction_drift: Drift | None = None,
    damping_drift: Drift | None = None,
    obs_dropped: float = 0.0,
    obs_dropped_duration: int = 1,
    obs_stuck: float = 0.0,
    obs_stuck_duration: int = 1,
    obs_delay: int = 0,
    action_repeated: int = 0,
    action_repeated_probability: float = 1.0,
    action_stuck: float = 0.0,
    action_stuck_duration: int = 1,
    action_dropped: float = 0.0,
    action_dropped_duration: int = 1,
    action_delay: int = 0,
    observation_keys: Sequence[str] | None = None,
    executed_action_key: str | None = None,
) -> TransformedEnv:
    """Appends the perturbation transforms that the given plain values ask for.

    A perturbation is added only when it does something: a std, probability, delay or
    drift above 0 (or an ``executed_action_key`` to record), a scale that is not ``None``,
    a distractor dimension above 0. The order is physics (mass, friction, damping, then
    their drifts), observation noise, dropped, stuck and delayed observations,
    distractors (so that the observation perturbations fall on the true observation only),
    then, from the env to the policy, repeated, stuck and dropped actions, action noise,
    delayed actions: the Real-World RL suite's order, in which the policy's action is
    delayed, then noised, dropped, stuck and repeated. Every value may come straight from
    a Hydra config (lists for ranges, dicts for per-element scales and schedules).

    Args:
        env: the env to perturb; a :class:`~torchrl.envs.TransformedEnv` gets
            the transforms appended in place, any other env is wrapped.
        obs_noise_std: :class:`ObservationNoise` std.
        action_noise_std: :class:`ActionNoise` std (clipped to the action bounds).
        mass_scale: :class:`MassScaling` scale: a factor, ``[low, high]`` or
            ``{body: factor}``.
        distractor_dim: number of :class:`SpuriousDistractors` dimensions,
            appended to ``"observation"``.
        friction_scale: :class:`FrictionScaling` scale.
        damping_scale: :class:`DampingScaling` scale.
        mass_drift: a :class:`ScheduledMassScaling` during each episode: a number is the
            ``std`` per step of a random walk in ``[0.25, 1.75]``, a mapping the
            transform's keywords (``{"schedule": "sine", "amplitude": 0.3}``).
        friction_drift: the same with :class:`ScheduledFrictionScaling`.
        damping_drift: the same with :class:`ScheduledDampingScaling`.
        obs_dropped: :class:`DroppedObservations` probability.
        obs_dropped_duration: its duration (steps).
        obs_stuck: :class:`StuckObservations` probability.
        obs_stuck_duration: its duration (steps).
        obs_delay: :class:`ObservationDelay` steps.
        action_repeated: :class:`RepeatedActions` duration, the steps a repeated action
            is applied again: with the default ``action_repeated_probability=1``, every
            action is held ``action_repeated + 1`` steps (the Real-World RL suite's
            repetition ``actions_steps``).
        action_repeated_probability: its probability.
        action_stuck: :class:`StuckActions` probability.
        action_stuck_duration: its duration (steps).
        action_dropped: :class:`DroppedActions` probability.
        action_dropped_duration: its duration (steps).
        action_delay: :class:`ActionDelay` steps.
        observation_keys: entries the observation perturbations fall on; defaults to
            every floating-point observation entry of ``env`` (and, for the dropped,
            stuck and delayed observations, every ``uint8`` image) but a reward
            accumulator (``RewardSum``'s ``episode_reward``) and a recorded executed action.
        executed_action_key: where the action transform closest to the env records the
            executed action.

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
        >>> env = apply_perturbations(make_dmc_env("finger", "spin"), obs_delay=3, action_delay=3)
        >>> [type(t).__name__ for t in env.transform][2:]
        ['ObservationDelay', 'ActionDelay']
    """
    transforms = perturbation_transforms(
        obs_noise_std,
        action_noise_std,
        mass_scale,
        distractor_dim,
        friction_scale=friction_scale,
        damping_scale=damping_scale,
        mass_drift=mass_drift,
        friction_drift=friction_drift,
        damping_drift=damping_drift,
        obs_dropped=obs_dropped,
        obs_dropped_duration=obs_dropped_duration,
        obs_stuck=obs_stuck,
        obs_stuck_duration=obs_stuck_duration,
        obs_delay=obs_delay,
        action_repeated=action_repeated,
        action_repeated_probability=action_repeated_probability,
        action_stuck=action_stuck,
        action_stuck_duration=action_stuck_duration,
        action_dropped=action_dropped,
        action_dropped_duration=action_dropped_duration,
        action_delay=action_delay,
        observation_keys=observation_keys,
        executed_action_key=executed_action_key,
    )
    if not isinstance(env, TransformedEnv):
        env = TransformedEnv(env)
    for transform in transforms:
        env.append_transform(transform)
    return env

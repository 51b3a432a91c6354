"""Returns of a deterministic policy under each level of a perturbation sweep."""

from __future__ import annotations

import functools
from collections.abc import Callable, Mapping, Sequence
from typing import Any

from tensordict.nn import TensorDictModuleBase
from torchrl.envs import EnvBase

from torchrl_mtc.envs.suites import env_suite
from torchrl_mtc.envs.sweeps import PerturbationSweep
from torchrl_mtc.evaluation.rollout import Episodes, make_batched_env, run_episodes


def robustness_sweep(
    policy: TensorDictModuleBase,
    make_env_fn: Callable[[dict[str, Any]], EnvBase],
    sweep: PerturbationSweep | str,
    levels: Sequence[float] | None = None,
    episodes: int = 30,
    *,
    max_steps: int = 1000,
    workers: int | None = None,
    parallel: bool = False,
    seed: int = 0,
    base_perturbation: Mapping[str, Any] | None = None,
    observation_shape: Sequence[int] | None = None,
    observation_key: str = "observation",
    on_episodes: Callable[[int], None] | None = None,
) -> list[dict[str, Any]]:
    """Runs ``episodes`` deterministic episodes of ``policy`` at every level of ``sweep``.

    For each level, ``workers`` copies of ``make_env_fn(perturbation)``, each with its perturbation
    transforms, are stepped as one batched env (:func:`~torchrl_mtc.evaluation.run_episodes`).
    Every level is seeded with ``seed``: the levels differ only by the perturbation.

    Args:
        policy: the actor.
        make_env_fn: builds one unbatched env from perturbation settings; picklable if ``parallel``.
        sweep: a :class:`~torchrl_mtc.envs.PerturbationSweep` or a ``"dmc"`` suite's sweep name.
        levels: the levels to evaluate; defaults to the sweep's own.
        episodes: episodes per level (the paper uses 30).
        max_steps: the longest episode.
        workers: envs stepped together; defaults to ``episodes`` (one round per level).
        parallel: step the envs in subprocesses (``ParallelEnv``), not in this one (``SerialEnv``).
        seed: seed of every level's batched env (initial states, noise draws).
        base_perturbation: settings every level keeps, e.g. the policy's distractors
            (``{"distractor_dim": 8}``).
        observation_shape: the policy's observation shape (without batch dimensions): a level
            whose env observes another shape raises instead of running.
        observation_key: the policy's observation entry.
        on_episodes: called with the number of episodes finished (progress bars).

    Returns:
        One row per episode: ``perturbation`` (the sweep's name), ``level``, ``episode``, ``return``
        and, when the env logs it (Meta-World), ``success`` (0 or 1).

    Raises:
        ValueError: for an unknown sweep name, or a level whose env observes another shape.

    Examples:
        >>> from torchrl_mtc.envs import make_env
        >>> env_fn = functools.partial(make_env, "dmc", "spin", domain="finger", episode_length=5)
        >>> policy = lambda td: td.set("action", td["observation"][..., :2].clamp(-1, 1) * 0)
        >>> rows = robustness_sweep(policy, lambda p: env_fn(perturbation=p), "mass",
        ...                         levels=[0.5, 1.0], episodes=2, max_steps=5)
        >>> [(row["level"], row["episode"]) for row in rows]
        [(0.5, 0), (0.5, 1), (1.0, 0), (1.0, 1)]
    """
    if isinstance(sweep, str):
        sweep = env_suite("dmc").sweep(sweep)
    if levels is not None:
        sweep = sweep.with_levels(levels)
    rows: list[dict[str, Any]] = []
    for level in sweep.levels:
        perturbation = sweep.perturbation(level, base_perturbation)
        env_fn = functools.partial(make_env_fn, perturbation)
        env = make_batched_env(env_fn, min(workers or episodes, episodes), parallel)
        try:
            _check_shape(env, observation_key, observation_shape, sweep.name, level, perturbation)
            env.set_seed(seed)
            result = run_episodes(
                policy,
                env,
                episodes,
                max_steps,
                observation_key=observation_key,
                on_episodes=on_episodes,
            )
        finally:
            if not env.is_closed:  # a batched env starts its sub-envs on first use
                env.close()
        rows += _episode_rows(sweep.name, level, result)
    return rows


def _check_shape(
    env: EnvBase,
    key: str,
    shape: Sequence[int] | None,
    sweep: str,
    level: float,
    perturbation: Mapping[str, Any],
) -> None:
    """Raises a ``ValueError`` when ``env`` observes ``key`` in another shape than ``shape``."""
    observed = list(env.observation_spec[key].shape[env.batch_dims :])
    if shape is not None and observed != list(shape):
        raise ValueError(
            f"at {sweep}={level} the env observes {key!r} of shape {observed}, "
            f"but the policy takes {list(shape)} (perturbation {perturbation})."
        )


def _episode_rows(name: str, level: float, result: Episodes) -> list[dict[str, Any]]:
    """The rows of one level's episodes (see :func:`robustness_sweep`)."""
    rows = []
    for episode, value in enumerate(result.returns):
        row = {"perturbation": name, "level": level, "episode": episode, "return": float(value)}
        if result.success is not None:
            row["success"] = float(result.success[episode])
        rows.append(row)
    return rows

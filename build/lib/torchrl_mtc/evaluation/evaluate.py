"""The paper's whole evaluation of one policy, written as files: :func:`evaluate_policy`.

``recipes/evaluate.py`` runs it on the policy of a run folder; any other TorchRL policy runs
through it the same way, so a policy trained elsewhere gets the same CSVs and figures, which
``recipes/aggregate.py`` reads beside the library's runs. The files, in an output folder:

- ``robustness.csv`` and ``robustness.png`` for the paper's four sweeps, or
  ``robustness_<name>.csv/.png`` for other sweeps (``_``-joined names), so that one more sweep
  never replaces the paper's: one row per episode with the columns :data:`ROBUSTNESS_COLUMNS`
  (and ``success`` where the env logs it); the figure shows the mean return per level with 90%
  intervals over episodes, each panel's axis labelled by its sweep;
- with ``metrics``: ``compressibility.csv`` (compressed bytes of each trajectory),
  ``predictability.csv`` (held-out NLL per horizon), ``trajectory.csv`` (the first trajectory's
  states and actions) and ``trajectories.png``;
- with ``video``: ``episode.mp4``, one deterministic episode of the unperturbed env.
"""

from __future__ import annotations

import csv
import functools
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from tensordict import NestedKey
from tensordict.nn import TensorDictModuleBase
from torchrl.envs import EnvBase

from torchrl_mtc.envs.factory import concatenated_observation_keys
from torchrl_mtc.envs.suites import env_suite
from torchrl_mtc.envs.sweeps import PAPER_SWEEPS, PerturbationSweep
from torchrl_mtc.evaluation.robustness import robustness_sweep
from torchrl_mtc.evaluation.rollout import make_batched_env
from torchrl_mtc.evaluation.trajectories import collect_trajectories
from torchrl_mtc.evaluation.video import record_episode
from torchrl_mtc.metrics import (
    action_predictability,
    mean_confidence_interval,
    plot_trajectories,
    trajectory_compressibility,
)

LABEL_KEYS = ("task", "method", "seed")
"""The labels that begin every row, by which ``recipes/aggregate.py`` groups the runs."""
ROBUSTNESS_COLUMNS = (*LABEL_KEYS, "perturbation", "level", "episode", "return")


def evaluate_policy(
    policy: TensorDictModuleBase,
    env_fn: Callable[[dict[str, Any]], EnvBase],
    out: str | Path,
    sweeps: Sequence[PerturbationSweep | str] | None = None,
    *,
    labels: Mapping[str, Any],
    episodes: int = 30,
    max_steps: int = 1000,
    metrics: bool = True,
    video: bool = False,
    family: str = "dmc",
    base_perturbation: Mapping[str, Any] | None = None,
    observation_key: NestedKey = "observation",
    observation_shape: Sequence[int] | None = None,
    observation_keys: Sequence[NestedKey] | None = None,
    workers: int | None = None,
    parallel: bool = False,
    seed: int = 0,
    trajectories: int = 30,
    trajectory_steps: int = 1000,
    horizons: Sequence[int] = (3, 5, 8, 10),
    predictor_epochs: int = 50,
    video_fps: int = 30,
    on_episodes: Callable[[int], None] | None = None,
) -> list[Path]:
    """Evaluates ``policy`` under perturbation sweeps and measures its trajectories (paper section 5),
    writing the files the module's docstring lists into ``out``.

    Before anything runs, an env of ``base_perturbation`` is checked against the policy's
    observation: ``observation_key`` present, of ``observation_shape`` and concatenated from
    ``observation_keys`` in that order, where given (:func:`check_observation`).

    Args:
        policy: any TorchRL policy: a module reading the env's observation and writing
            ``"action"``, run with ``ExplorationType.DETERMINISTIC``.
        env_fn: ``env_fn(perturbation) -> env``: one unbatched env with the
            :class:`~torchrl_mtc.envs.Perturbation` settings of the mapping applied, e.g.
            ``lambda p: make_env("dmc", "stand", domain="walker", perturbation=p)``; picklable
            if ``parallel``.
        out: the output folder (made if missing).
        sweeps: :class:`~torchrl_mtc.envs.PerturbationSweep`\\ s, or names of ``family``'s sweeps;
            ``None``: the paper's four. A ``"distractors"`` name evaluates the policy's own
            distractor dimensions (``base_perturbation``'s ``distractor_dim``, 0 without), the
            only ones its observation fits.
        labels: ``task``, ``method`` and ``seed``, the first columns of every row.
        episodes: deterministic episodes per level (paper: 30).
        max_steps: the longest episode.
        metrics: measure trajectories' compressibility and predictability.
        video: record ``episode.mp4`` (``MUJOCO_GL=egl`` headless, and ``imageio-ffmpeg``).
        family: the env family whose sweeps the names are (:data:`~torchrl_mtc.envs.ENV_SUITES`).
        base_perturbation: settings every env keeps, e.g. ``{"distractor_dim": 8}``.
        observation_key: the observation the policy reads and the trajectories record.
        observation_shape: the shape the policy takes, ``None``: unchecked.
        observation_keys: the entries the policy's observation concatenates, in order;
            ``None``: unchecked.
        workers, parallel: envs stepped together (default: one per episode) and whether in
            subprocesses (:func:`~torchrl_mtc.evaluation.make_batched_env`).
        seed: seed of every batched env, the same for every level.
        trajectories, trajectory_steps: trajectories measured and their length (cut to
            ``max_steps``; paper: 30 of 1000).
        horizons, predictor_epochs: prediction horizons and training epochs of
            :func:`~torchrl_mtc.metrics.action_predictability`.
        video_fps: frames per second of the video.
        on_episodes: called with the number of episodes (sweep levels, then trajectories) each
            round finishes, e.g. a progress bar's ``update``.

    Returns:
        The files written, in that order.

    Raises:
        ValueError: for labels other than :data:`LABEL_KEYS`, an unknown sweep, or an env
            whose observation does not fit the policy (before any episode).

    Examples:
        >>> import tempfile
        >>> from torchrl_mtc.envs import make_env
        >>> env_fn = lambda p: make_env("dmc", "spin", domain="finger", episode_length=5, perturbation=p)
        >>> policy = lambda td: td.set("action", td["observation"][..., :2] * 0)
        >>> files = evaluate_policy(policy, env_fn, tempfile.mkdtemp(), ["mass"], episodes=2,
        ...                         max_steps=5, metrics=False,
        ...                         labels={"task": "finger_spin", "method": "zero", "seed": 0})
        >>> [path.name for path in files]
        ['robustness_mass.csv', 'robustness_mass.png']
    """
    if sorted(labels) != sorted(LABEL_KEYS):
        raise ValueError(f"labels={dict(labels)} must hold exactly {list(LABEL_KEYS)}.")
    labels = {key: labels[key] for key in LABEL_KEYS}  # the column order, whatever the mapping's
    base_perturbation = dict(base_perturbation or {})
    resolved = _resolve_sweeps(sweeps, family, base_perturbation)
    names = [sweep.name for sweep in resolved]
    stem = "robustness" if names == list(PAPER_SWEEPS) else "_".join(["robustness", *names])
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    probe = env_fn(base_perturbation)
    try:
        check_observation(probe, observation_key, observation_shape, observation_keys)
    finally:
        probe.close()

    rows = []
    for sweep in resolved:
        sweep_rows = robustness_sweep(
            policy, env_fn, sweep, episodes=episodes, max_steps=max_steps, workers=workers, parallel=parallel,
            seed=seed, base_perturbation=base_perturbation, observation_shape=observation_shape,
            observation_key=observation_key, on_episodes=on_episodes,
        )
        rows.extend({**labels, **row} for row in sweep_rows)
    columns = ROBUSTNESS_COLUMNS + (("success",) if "success" in rows[0] else ())
    title = f"{labels['task']} {labels['method']} seed {labels['seed']}"
    files = [
        write_csv(out / f"{stem}.csv", rows, columns),
        plot_sweeps(rows, resolved, out / f"{stem}.png", title),
    ]
    if metrics:
        env = make_batched_env(
            functools.partial(env_fn, base_perturbation), min(workers or trajectories, trajectories), parallel
        )
        env.set_seed(seed)
        files += _measure_trajectories(
            policy, env, out, labels, trajectories, min(trajectory_steps, max_steps), observation_key,
            horizons=horizons, predictor_epochs=predictor_epochs, seed=seed, on_episodes=on_episodes,
        )
    if video:
        env = env_fn(base_perturbation)
        env.set_seed(seed)
        files.append(record_episode(policy, env, out / "episode.mp4", max_steps, fps=video_fps)[0])
        env.close()
    return files


def _measure_trajectories(
    policy: TensorDictModuleBase,
    env: EnvBase,
    out: Path,
    labels: Mapping[str, Any],
    trajectories: int,
    steps: int,
    observation_key: NestedKey,
    *,
    horizons: Sequence[int],
    predictor_epochs: int,
    seed: int,
    on_episodes: Callable[[int], None] | None,
) -> list[Path]:
    """Collects ``trajectories`` of ``steps`` from the batched ``env`` (closed after) and writes
    their metrics (:func:`write_trajectory_metrics`)."""
    states, actions = collect_trajectories(policy, env, trajectories, steps, observation_key=observation_key)
    env.close()
    if on_episodes is not None:
        on_episodes(trajectories)
    return write_trajectory_metrics(
        out, labels, states, actions, horizons=horizons, predictor_epochs=predictor_epochs, seed=seed,
        plot_steps=min(steps, 250),
    )


def _resolve_sweeps(
    sweeps: Sequence[PerturbationSweep | str] | None, family: str, base_perturbation: Mapping[str, Any]
) -> list[PerturbationSweep]:
    """The sweeps to run (see :func:`evaluate_policy`'s ``sweeps``)."""
    resolved = []
    for sweep in list(PAPER_SWEEPS) if sweeps is None else sweeps:
        if isinstance(sweep, str):
            name, sweep = sweep, env_suite(family).sweep(sweep)
            if name == "distractors":
                sweep = sweep.with_levels([base_perturbation.get("distractor_dim", 0)])
        resolved.append(sweep)
    if not resolved:
        raise ValueError("sweeps=[] evaluates nothing; give at least one sweep, or None for the paper's.")
    return resolved


def check_observation(
    env: EnvBase,
    observation_key: NestedKey = "observation",
    observation_shape: Sequence[int] | None = None,
    observation_keys: Sequence[NestedKey] | None = None,
    *,
    policy: str = "the policy",
    env_name: str = "the env",
) -> None:
    """Raises a one-line ``ValueError`` when ``env``'s observation does not fit the policy.

    The same state concatenated in another order is another vector of the same shape: with
    ``observation_keys``, the entries that ``env`` concatenates into ``observation_key``
    (:func:`~torchrl_mtc.envs.concatenated_observation_keys`) must be these, in this order.

    Args:
        env: an unbatched env.
        observation_key: the entry the policy reads.
        observation_shape: its shape without batch dimensions; ``None``: unchecked.
        observation_keys: the entries it concatenates, in order; ``None``: unchecked.
        policy, env_name: how the message names the policy and the env.

    Examples:
        >>> from torchrl_mtc.envs import make_env
        >>> env = make_env("dmc", "stand", domain="walker", observation_keys=["height", "orientations", "velocity"])
        >>> check_observation(env, "observation", [24], ["orientations", "height", "velocity"])
        Traceback (most recent call last):
        ...
        ValueError: the policy reads 'observation' concatenated from ['orientations', 'height', 'velocity'], but the env concatenates ['height', 'orientations', 'velocity']: the same state in another order; build the env with make_env(..., observation_keys=['orientations', 'height', 'velocity']).
    """
    observed = list(env.observation_spec.keys(True))
    if observation_key not in observed:
        raise ValueError(f"{policy} reads {observation_key!r}, which {env_name} does not observe (it observes {observed}).")
    shape = list(env.observation_spec[observation_key].shape)
    if observation_shape is not None and shape != list(observation_shape):
        raise ValueError(
            f"{policy} takes {observation_key!r} of shape {list(observation_shape)}, but {env_name} "
            f"observes shape {shape}; evaluate it on the task it was trained on."
        )
    if observation_keys is None:
        return
    expected = list(observation_keys)
    concatenated = concatenated_observation_keys(env, observation_key)
    if concatenated is None:
        raise ValueError(
            f"{policy} reads {observation_key!r} concatenated from {expected}, but no CatTensors of "
            f"{env_name} says what its {observation_key!r} concatenates; build it with "
            f"make_env(..., observation_keys={expected}), or pass observation_keys=None to skip the check."
        )
    if list(concatenated) != expected:
        raise ValueError(
            f"{policy} reads {observation_key!r} concatenated from {expected}, but {env_name} "
            f"concatenates {list(concatenated)}: the same state in another order; build the env with "
            f"make_env(..., observation_keys={expected})."
        )


def write_csv(path: Path, rows: Sequence[Mapping[str, Any]], columns: Sequence[str]) -> Path:
    """Writes ``rows`` (dicts) with the given columns, in that order."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", newline="") as file:
        writer = csv.DictWriter(file, fieldnames=list(columns))
        writer.writeheader()
        writer.writerows(rows)
    return path


def plot_sweeps(
    rows: Sequence[Mapping[str, Any]], sweeps: Sequence[PerturbationSweep], path: Path, title: str
) -> Path:
    """One panel per sweep: mean return (and success rate) over episodes, with 90% intervals."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    measures = ["return"] + (["success"] if "success" in rows[0] else [])
    figure, axes = plt.subplots(
        len(measures), len(sweeps), figsize=(3.6 * len(sweeps), 2.8 * len(measures)), squeeze=False
    )
    for column, sweep in enumerate(sweeps):
        for row_index, measure in enumerate(measures):
            axis = axes[row_index, column]
            values = [
                [r[measure] for r in rows if r["perturbation"] == sweep.name and r["level"] == level]
                for level in sweep.levels
            ]
            means = np.array([np.mean(v) for v in values])
            half_widths = np.array([mean_confidence_interval(v)[1] if len(v) > 1 else 0.0 for v in values])
            axis.plot(sweep.levels, means, marker="o")
            axis.fill_between(sweep.levels, means - half_widths, means + half_widths, alpha=0.2)
            axis.set_xlabel(sweep.label)
            axis.set_ylabel("success rate" if measure == "success" else "return")
    figure.suptitle(title)
    figure.tight_layout()
    figure.savefig(path, dpi=120)
    plt.close(figure)
    return path


def write_trajectory_metrics(
    out: Path,
    labels: Mapping[str, Any],
    states: np.ndarray,
    actions: np.ndarray,
    *,
    horizons: Sequence[int],
    predictor_epochs: int,
    seed: int,
    plot_steps: int,
) -> list[Path]:
    """Writes compressibility.csv, predictability.csv, trajectory.csv (the first trajectory) and
    trajectories.png of the ``[N, T, dim]`` states and actions of the measured trajectories."""
    sizes = trajectory_compressibility(zip(states, actions, strict=True))
    files = [
        write_csv(
            out / "compressibility.csv",
            [
                {**labels, "trajectory": i, "steps": states.shape[1], "compressed_bytes": int(size)}
                for i, size in enumerate(sizes)
            ],
            (*labels, "trajectory", "steps", "compressed_bytes"),
        )
    ]
    nll = action_predictability(actions, horizons=tuple(horizons), epochs=predictor_epochs, seed=seed)
    files.append(
        write_csv(
            out / "predictability.csv",
            [{**labels, "horizon": horizon, "nll": value} for horizon, value in nll.items()],
            (*labels, "horizon", "nll"),
        )
    )
    state_columns = [f"state_{i}" for i in range(states.shape[2])]
    action_columns = [f"action_{i}" for i in range(actions.shape[2])]
    first_trajectory = [
        {
            **labels,
            "step": t,
            **dict(zip(state_columns, state, strict=True)),
            **dict(zip(action_columns, action, strict=True)),
        }
        for t, (state, action) in enumerate(zip(states[0].tolist(), actions[0].tolist(), strict=True))
    ]
    files.append(
        write_csv(out / "trajectory.csv", first_trajectory, (*labels, "step", *state_columns, *action_columns))
    )
    method = labels["method"]
    files.append(
        plot_trajectories(
            {method: states[0]},
            {method: actions[0]},
            out / "trajectories.png",
            state_dims=tuple(range(min(2, states.shape[2]))),
            action_dims=tuple(range(min(2, actions.shape[2]))),
            num_steps=plot_steps,
        )
    )
    return files

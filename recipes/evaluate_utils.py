"""Helpers of ``evaluate.py``: the run to evaluate, its envs, and the files written."""

from __future__ import annotations

import csv
import functools
import os
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from omegaconf import DictConfig, OmegaConf
from torchrl.envs import EnvBase
from torchrl.modules import ProbabilisticActor

from torchrl_mtc.envs import PAPER_SWEEPS, SWEEPS, PerturbationSweep, env_suite, make_env
from torchrl_mtc.metrics import (
    action_predictability,
    mean_confidence_interval,
    plot_trajectories,
    trajectory_compressibility,
)
from torchrl_mtc.modules.spec import NetworkSpec
from torchrl_mtc.training import CheckpointManager, actor_from_payload, load_policy, network_spec

# Launchers such as submitit run each job in a fresh interpreter that unpickles it and imports
# the recipes' helper modules; it inherits this environment, so their folder goes on its path.
os.environ["PYTHONPATH"] = os.pathsep.join(
    path for path in (str(Path(__file__).resolve().parent), os.environ.get("PYTHONPATH")) if path
)


ALL_SWEEPS = "all"
ROBUSTNESS_COLUMNS = ("task", "method", "seed", "perturbation", "level", "episode", "return")


@dataclass
class EvaluatedRun:
    """A trained policy with the env settings and labels of its run."""

    actor: ProbabilisticActor
    networks: NetworkSpec
    env: DictConfig
    perturbation: dict[str, Any]
    task: str
    method: str
    seed: int
    folder: Path


def sweep_names(sweep: str) -> list[str]:
    """The sweeps that ``sweep=`` asks for (one name, or every paper sweep for ``all``; the
    Real-World RL suite's sweeps run one at a time)."""
    if sweep == ALL_SWEEPS:
        return list(PAPER_SWEEPS)
    if sweep not in SWEEPS:
        known = [*SWEEPS, ALL_SWEEPS]
        raise ValueError(f"sweep={sweep!r} is unknown; choose one of {known}.")
    return [sweep]


def robustness_stem(sweep: str) -> str:
    """The name of the robustness files of ``sweep=``: ``robustness`` for the paper's four,
    ``robustness_<sweep>`` for one sweep, so that evaluating one more sweep keeps the others'.

    Examples:
        >>> robustness_stem("all"), robustness_stem("action_delay")
        ('robustness', 'robustness_action_delay')
    """
    return "robustness" if sweep == ALL_SWEEPS else f"robustness_{sweep}"


def resolve_sweeps(cfg: DictConfig, run: EvaluatedRun) -> list[PerturbationSweep]:
    """The sweeps to run, at the paper's levels for the run's env family unless ``levels=``.

    A policy only takes observations of the size it was trained on, so the distractor sweep
    defaults to the run's own number of distractor dimensions (train one run per number to
    compare them).
    """
    names = sweep_names(cfg.sweep)
    if cfg.levels is not None and len(names) > 1:
        raise ValueError(
            f"levels={list(cfg.levels)} needs a single sweep, got sweep={cfg.sweep!r}."
        )
    sweeps = []
    for name in names:
        sweep = env_suite(run.env.family).sweep(name)
        if cfg.levels is not None:
            sweep = sweep.with_levels(list(cfg.levels))
        elif name == "distractors":
            sweep = sweep.with_levels([run.perturbation.get("distractor_dim", 0)])
        sweeps.append(sweep)
    return sweeps


def _load_policy(folder: Path, policy_file: Path | None) -> tuple[ProbabilisticActor, dict[str, Any]]:
    """The actor and payload of ``policy_file``, or else of the run's latest readable checkpoint."""
    if policy_file is not None:
        return load_policy(policy_file)
    found = CheckpointManager(folder / "checkpoints").load_latest_readable()
    if found is None:
        raise ValueError(
            f"run={str(folder)!r} holds no policy.pt and no readable checkpoints/checkpoint_*.pt; "
            "pass a training run folder or a policy file."
        )
    path, state = found
    return actor_from_payload(state.get("policy"), source=f"the policy of {path}"), state["policy"]


def load_run(run: str) -> EvaluatedRun:
    """The policy of a run folder (``policy.pt``, else the latest checkpoint) or a policy file.

    The env settings come from the run's ``config.yaml``; a policy file outside a run folder
    carries its task's env settings in its metadata.

    Raises:
        ValueError: when ``run`` is neither a policy file nor a folder with a policy or a
            checkpoint.
    """
    path = Path(run)
    if path.is_file():
        folder, policy_file = path.parent, path
    elif path.is_dir():
        folder, policy_file = path, (path / "policy.pt" if (path / "policy.pt").exists() else None)
    else:
        raise ValueError(
            f"run={run!r} does not exist; pass a training run folder or a policy file."
        )
    run_config = (
        OmegaConf.load(folder / "config.yaml") if (folder / "config.yaml").exists() else None
    )
    actor, payload = _load_policy(folder, policy_file)
    metadata = payload["metadata"]
    if run_config is not None:
        env_config = run_config.env
        perturbation = OmegaConf.to_container(run_config.get("perturbation") or {}, resolve=True)
    else:
        env_config, perturbation = OmegaConf.create(metadata["env"]), {}
    return EvaluatedRun(
        actor=actor,
        networks=network_spec(payload),
        env=env_config,
        # Evaluation envs are clean but for the distractors: the policy observes them.
        perturbation={"distractor_dim": perturbation["distractor_dim"]}
        if perturbation.get("distractor_dim")
        else {},
        task=str(metadata["task"]),
        method=str(metadata["algo"]),
        seed=int(metadata["seed"]),
        folder=folder,
    )


def evaluation_env(
    perturbation: Mapping[str, Any],
    *,
    env: Mapping[str, Any],
    max_steps: int,
    networks: NetworkSpec | None = None,
) -> EnvBase:
    """One evaluation env of the run's task with the given perturbations.

    With the policy's ``networks`` it stacks the observations the actor reads as in training
    (:meth:`NetworkSpec.stack_history`, for a history policy), on top of the perturbations: the
    policy sees the perturbed observations stacked.
    """
    task_env = make_env(
        env["family"],
        env["task"],
        domain=env.get("domain"),
        episode_length=max_steps,
        perturbation=dict(perturbation),
        **env.get("options", {}),
    )
    return task_env if networks is None else networks.stack_history(task_env)


def make_env_fn(run: EvaluatedRun, max_steps: int) -> Callable[[Mapping[str, Any]], EnvBase]:
    """``perturbation -> env`` for :func:`~torchrl_mtc.evaluation.robustness_sweep` (picklable),
    with the observation stacking of the run's policy."""
    return functools.partial(
        evaluation_env,
        env=OmegaConf.to_container(run.env, resolve=True),
        max_steps=max_steps,
        networks=run.networks,
    )


def check_observation(run: EvaluatedRun, env: EnvBase) -> None:
    """Raises a ``ValueError`` when the policy does not take the env's observation."""
    key = run.networks.observation_key
    expected = list(run.networks.observation_shape)
    task = f"{run.env.family} task {run.env.name}"
    if key not in env.observation_spec.keys(True):
        raise ValueError(
            f"the policy (trained on {run.task}) reads {key!r}, which {task} does not observe."
        )
    shape = list(env.observation_spec[key].shape)
    if shape != expected:
        raise ValueError(
            f"the policy of {run.folder} (trained on {run.task}) takes {key!r} of shape {expected}, "
            f"but {task} observes shape {shape}; evaluate it on the task it was trained on."
        )


def check_settings(cfg: DictConfig) -> None:
    """Refuses counts that cannot work, naming the key and what is allowed."""
    for key in ("episodes", "trajectories", "trajectory_steps", "predictor_epochs"):
        value = cfg[key]
        if not isinstance(value, int) or isinstance(value, bool) or value < 1:
            raise ValueError(f"{key}={value!r} is not allowed: {key} must be an integer >= 1.")
    for key in ("workers", "max_steps"):
        value = cfg[key]
        if value is not None and (not isinstance(value, int) or isinstance(value, bool) or value < 1):
            raise ValueError(f"{key}={value!r} is not allowed: {key} must be null or an integer >= 1.")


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
                [
                    r[measure]
                    for r in rows
                    if r["perturbation"] == sweep.name and r["level"] == level
                ]
                for level in sweep.levels
            ]
            means = np.array([np.mean(v) for v in values])
            half_widths = np.array(
                [mean_confidence_interval(v)[1] if len(v) > 1 else 0.0 for v in values]
            )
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
    cfg: DictConfig,
    *,
    plot_steps: int,
) -> None:
    """Writes compressibility.csv, predictability.csv, trajectory.csv (the first trajectory) and
    trajectories.png of the ``[N, T, dim]`` states and actions of the measured trajectories."""
    sizes = trajectory_compressibility(zip(states, actions, strict=True))
    write_csv(
        out / "compressibility.csv",
        [
            {**labels, "trajectory": i, "steps": states.shape[1], "compressed_bytes": int(size)}
            for i, size in enumerate(sizes)
        ],
        (*labels, "trajectory", "steps", "compressed_bytes"),
    )
    nll = action_predictability(actions, horizons=tuple(cfg.horizons), epochs=cfg.predictor_epochs, seed=cfg.seed)
    write_csv(
        out / "predictability.csv",
        [{**labels, "horizon": horizon, "nll": value} for horizon, value in nll.items()],
        (*labels, "horizon", "nll"),
    )
    state_columns = [f"state_{i}" for i in range(states.shape[2])]
    action_columns = [f"action_{i}" for i in range(actions.shape[2])]
    first_trajectory = [
        {**labels, "step": t, **dict(zip(state_columns, state, strict=True)), **dict(zip(action_columns, action, strict=True))}
        for t, (state, action) in enumerate(zip(states[0].tolist(), actions[0].tolist(), strict=True))
    ]
    write_csv(out / "trajectory.csv", first_trajectory, (*labels, "step", *state_columns, *action_columns))
    method = labels["method"]
    plot_trajectories(
        {method: states[0]},
        {method: actions[0]},
        out / "trajectories.png",
        state_dims=tuple(range(min(2, states.shape[2]))),
        action_dims=tuple(range(min(2, actions.shape[2]))),
        num_steps=plot_steps,
    )

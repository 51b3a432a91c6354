"""Helpers of ``evaluate.py``: the policy to evaluate (a run's, or one trained elsewhere) and its envs."""

from __future__ import annotations

import functools
import importlib
import os
import sys
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from omegaconf import DictConfig, OmegaConf
from tensordict import NestedKey
from tensordict.nn import TensorDictModuleBase
from torchrl.envs import EnvBase

from torchrl_mtc.envs import PAPER_SWEEPS, SWEEPS, PerturbationSweep, env_suite, make_env
from torchrl_mtc.evaluation import check_observation as check_policy_observation
from torchrl_mtc.modules.spec import NetworkSpec
from torchrl_mtc.training import CheckpointManager, actor_from_payload, load_policy, network_spec
from torchrl_mtc.training.policy_file import policy_metadata, recorded_observation_keys

ALL_SWEEPS = "all"


@dataclass
class EvaluatedRun:
    """A policy with the env settings and labels it is evaluated with.

    A run's policy has its :class:`NetworkSpec` (``networks``) and the env of the run's config;
    a policy trained elsewhere (``policy=``) has no spec, and either an env config (``env=``) or
    the user's ``env_fn`` (``env_fn=``).
    """

    actor: TensorDictModuleBase
    networks: NetworkSpec | None
    env: DictConfig | None
    perturbation: dict[str, Any]
    task: str
    method: str
    seed: int
    folder: Path | None
    observation_keys: tuple[NestedKey, ...] | None = None
    env_fn: Callable[[dict[str, Any]], EnvBase] | None = None

    @property
    def observation_key(self) -> NestedKey:
        """The observation the policy reads (and the trajectories record)."""
        if self.networks is not None:
            return self.networks.observation_key
        return env_suite(self.env.family).observation_key if self.env is not None else "observation"

    @property
    def family(self) -> str:
        """The env family whose sweeps are run (``dmc``'s for an ``env_fn``)."""
        return self.env.family if self.env is not None else "dmc"

    @property
    def labels(self) -> dict[str, Any]:
        return {"task": self.task, "method": self.method, "seed": self.seed}


def sweep_names(sweep: str) -> list[str]:
    """The sweeps that ``sweep=`` asks for (one name, or every paper sweep for ``all``; the
    Real-World RL suite's sweeps run one at a time)."""
    if sweep == ALL_SWEEPS:
        return list(PAPER_SWEEPS)
    if sweep not in SWEEPS:
        known = [*SWEEPS, ALL_SWEEPS]
        raise ValueError(f"sweep={sweep!r} is unknown; choose one of {known}.")
    return [sweep]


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
        sweep = env_suite(run.family).sweep(name)
        if cfg.levels is not None:
            sweep = sweep.with_levels(list(cfg.levels))
        elif name == "distractors":
            sweep = sweep.with_levels([run.perturbation.get("distractor_dim", 0)])
        sweeps.append(sweep)
    return sweeps


def _load_policy(folder: Path, policy_file: Path | None) -> tuple[TensorDictModuleBase, dict[str, Any]]:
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
            checkpoint, or when the policy's metadata lacks a key it needs
            (:data:`~torchrl_mtc.training.policy_file.METADATA_KEYS`).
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
    source = str(policy_file or folder)
    if run_config is not None:
        metadata = policy_metadata(payload, ("task", "algo", "seed"), source)
        env_config = run_config.env
        perturbation = OmegaConf.to_container(run_config.get("perturbation") or {}, resolve=True)
    else:
        metadata = policy_metadata(payload, ("task", "algo", "seed", "env"), source)
        missing = [key for key in ("name", "family", "task", "episode_length") if key not in metadata["env"]]
        if missing:
            raise ValueError(
                f"the metadata 'env' of {source} lacks {missing}; it is the task's config, as in "
                "configs/env/<family>/<task>.yaml."
            )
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
        observation_keys=recorded_observation_keys(payload),
    )


def import_function(reference: str, key: str) -> Callable[..., Any]:
    """The function named by ``module:function`` (``module`` importable from the working directory).

    Raises:
        ValueError: naming ``key`` when ``reference`` is not ``module:function`` or names nothing
            callable.
    """
    module_name, _, name = reference.partition(":")
    if not module_name or not name:
        raise ValueError(f"{key}={reference!r} is not module:function, e.g. {key}=my_module:make_{key}.")
    if os.getcwd() not in sys.path:
        sys.path.insert(0, os.getcwd())
    try:
        found: Any = importlib.import_module(module_name)
    except ImportError as error:
        raise ValueError(f"{key}={reference!r}: cannot import {module_name!r} ({error}).") from error
    for part in name.split("."):
        found = getattr(found, part, None)
    if not callable(found):
        raise ValueError(f"{key}={reference!r}: {module_name!r} has no function {name!r}.")
    return found


def load_foreign_policy(cfg: DictConfig) -> EvaluatedRun:
    """The policy that ``policy=module:function`` returns, with the env of ``env=`` or ``env_fn=``.

    ``function(env)`` gets one unperturbed evaluation env (for its specs) and returns the policy;
    ``env_fn=module:function`` gives ``function(perturbation) -> env`` instead of a configured env.
    The labels default to the env's name (the ``env_fn``'s function name), the policy's module
    and seed 0.

    Raises:
        ValueError: for a reference that imports nothing, neither or both of ``env=`` and
            ``env_fn=``, or ``env_fn=`` without ``max_steps=``.
    """
    make_policy = import_function(cfg.policy, "policy")
    env_config = cfg.get("env")
    if (env_config is None) == (cfg.env_fn is None):
        raise ValueError(
            "policy= needs the env to evaluate it in: env=<family>/<task> (configs/env, e.g. "
            "env=dmc/walker_stand) or env_fn=<module:function>, one of them."
        )
    user_env_fn = None if cfg.env_fn is None else import_function(cfg.env_fn, "env_fn")
    if user_env_fn is not None and cfg.max_steps is None:
        raise ValueError("env_fn= needs max_steps=, the episode length, which env= configs hold.")
    if user_env_fn is not None:
        env = user_env_fn({})
    else:
        env = evaluation_env(
            {},
            env=OmegaConf.to_container(env_config, resolve=True),
            max_steps=cfg.max_steps or env_config.episode_length,
            observation_keys=cfg.observation_keys,
        )
    policy = make_policy(env)
    env.close()
    if not callable(policy):
        raise ValueError(f"policy={cfg.policy!r} returned {type(policy).__name__}, not a policy module.")
    return EvaluatedRun(
        actor=policy,
        networks=None,
        env=env_config,
        perturbation={},
        task=str(env_config.name if env_config is not None else cfg.env_fn.partition(":")[2]),
        method=cfg.policy.partition(":")[0],
        seed=0,
        folder=None,
        env_fn=user_env_fn,
    )


def load_policy_to_evaluate(cfg: DictConfig) -> EvaluatedRun:
    """The policy of ``run=`` or of ``policy=``, with the labels ``labels.*`` sets."""
    if (cfg.run is None) == (cfg.policy is None):
        raise ValueError(
            "give run=<run folder or policy file>, or policy=<module:function> for a policy trained "
            "elsewhere, one of them."
        )
    if cfg.run is not None:
        if cfg.get("env") is not None or cfg.env_fn is not None:
            raise ValueError("env= and env_fn= go with policy=; run= evaluates on the run's own env.")
        run = load_run(cfg.run)
    else:
        run = load_foreign_policy(cfg)
    for key in ("task", "method", "seed"):
        if cfg.labels[key] is not None:
            setattr(run, key, int(cfg.labels[key]) if key == "seed" else str(cfg.labels[key]))
    return run


def evaluation_env(
    perturbation: Mapping[str, Any],
    *,
    env: Mapping[str, Any],
    max_steps: int,
    networks: NetworkSpec | None = None,
    observation_keys: Sequence[NestedKey] | None = None,
) -> EnvBase:
    """One evaluation env of the run's task with the given perturbations.

    With the policy's ``networks`` it stacks the observations the actor reads as in training
    (:meth:`NetworkSpec.stack_history`, for a history policy), on top of the perturbations: the
    policy sees the perturbed observations stacked. ``observation_keys`` orders the entries of a
    concatenated observation (``None``: the env config's ``options``, else the suite's order).
    """
    options = dict(env.get("options", {}))
    if observation_keys is not None:
        options["observation_keys"] = list(observation_keys)
    task_env = make_env(
        env["family"],
        env["task"],
        domain=env.get("domain"),
        episode_length=max_steps,
        perturbation=dict(perturbation),
        **options,
    )
    return task_env if networks is None else networks.stack_history(task_env)


def make_env_fn(
    run: EvaluatedRun, max_steps: int, observation_keys: Sequence[NestedKey] | None = None
) -> Callable[[Mapping[str, Any]], EnvBase]:
    """``perturbation -> env`` for :func:`~torchrl_mtc.evaluation.evaluate_policy` (picklable),
    with the observation stacking of the run's policy, its entries in ``observation_keys``'
    order, else in the order the policy file records; the user's ``env_fn`` as it is."""
    if run.env_fn is not None:
        if observation_keys is not None:
            raise ValueError("observation_keys= orders the entries of env=; env_fn= builds its env itself.")
        return run.env_fn
    if observation_keys is None and env_suite(run.env.family).orders_observation:
        observation_keys = run.observation_keys
    return functools.partial(
        evaluation_env,
        env=OmegaConf.to_container(run.env, resolve=True),
        max_steps=max_steps,
        networks=run.networks,
        observation_keys=None if observation_keys is None else list(observation_keys),
    )


def check_observation(run: EvaluatedRun, env: EnvBase) -> None:
    """Raises a one-line ``ValueError`` when the policy does not take the env's observation: its
    key, shape (a run's policy) or the order of its concatenated entries (where recorded)."""
    where = f" of {run.folder}" if run.folder is not None else ""
    env_name = f"{run.env.family} task {run.env.name}" if run.env is not None else "the env of env_fn"
    check_policy_observation(
        env,
        run.observation_key,
        run.networks.observation_shape if run.networks is not None else None,
        run.observation_keys,
        policy=f"the policy{where} (trained on {run.task})" if run.networks is not None else "the policy",
        env_name=env_name,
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

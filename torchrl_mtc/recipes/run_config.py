"""What ``mtc_sac.py`` accepts: the command line's group options and every config value.

Everything here runs before training and before the run folder is written; each problem is one
``ValueError`` naming the full key, the value and what is allowed. The rules of a library object
are its own: the config's perturbations, env, networks and loss are built, and their refusal is
said under the config's key (:func:`naming`, :class:`~torchrl_mtc.objectives.argument_error.ArgumentError`);
what is checked here involves the config itself (types, groups together, the frame arithmetic). :func:`config_errors` (which
``evaluate.py`` uses too) turns it into one line on stderr and exit status 2.
"""

from __future__ import annotations

import importlib.util
import logging
import math
import os
import sys
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import torch
from omegaconf import DictConfig, OmegaConf

from torchrl_mtc.envs import env_suite
from torchrl_mtc.envs.perturbation import PERTURBATION_SETTINGS, Perturbation
from torchrl_mtc.objectives import PRESETS, preset, preset_value
from torchrl_mtc.objectives.argument_error import ArgumentError
from torchrl_mtc.recipes.mtc_sac_utils import make_loss_module, make_network_spec, make_task_env
from torchrl_mtc.training import cpu_has_native_bf16

#: The recipes' Hydra configs (the repository's ``configs/``).
CONFIG_DIR = Path(__file__).resolve().parents[2] / "configs"
COMPILE_MODES = (None, "default", "reduce-overhead", "max-autotune", "max-autotune-no-cudagraphs")
LOGGER_PACKAGES = {"csv": None, "tensorboard": "tensorboard", "wandb": "wandb", "mlflow": "mlflow"}
#: The exit status of a refused config (the shell's convention for a usage error).
CONFIG_ERROR_STATUS = 2


def register_resolvers() -> None:
    """Registers the resolvers of the recipes' configs with OmegaConf (again: replaced).

    ``${preset:key,default}`` (configs/algo): the value the algo's preset fixes, else the
    default; ``${run_dir:resume,default}`` (``hydra.run.dir``): the ``resume=`` folder, else the
    default, a new one.
    """
    OmegaConf.register_new_resolver(
        "preset", lambda key, default, *, _parent_: preset_value(_parent_.preset, key, default), replace=True
    )
    OmegaConf.register_new_resolver("run_dir", lambda resume, default: resume or default, replace=True)


@contextmanager
def config_errors() -> Iterator[None]:
    """Reports a ``ValueError`` raised inside as its message, one line on stderr, and exit status 2.

    The recipes read and build everything from the config inside it, so a bad value ends the
    run with the message that names it, not a traceback. With ``HYDRA_FULL_ERROR=1`` the error
    propagates with its whole traceback, as any other error does.
    """
    try:
        yield
    except ValueError as error:
        if os.environ.get("HYDRA_FULL_ERROR") == "1":
            raise
        print(error, file=sys.stderr)
        raise SystemExit(CONFIG_ERROR_STATUS) from None


@contextmanager
def naming(key: str, value: Any) -> Iterator[None]:
    """Reports a ``ValueError`` or ``TypeError`` raised inside as ``key=value: <its message>``.

    For the checks that library code makes (a perturbation transform's): it names its own
    argument but not the config key the value came from.
    """
    try:
        yield
    except (TypeError, ValueError) as error:
        raise ValueError(f"{key}={value!r}: {error}") from error


def available_options(group: str, config_dir: Path = CONFIG_DIR) -> list[str]:
    """The options of a config group, e.g. ``dmc/finger_spin`` for ``env`` (bases like ``_state`` excluded)."""
    root = config_dir / group
    return sorted(
        str(p.relative_to(root).with_suffix("")) for p in root.rglob("*.yaml") if not p.name.startswith("_")
    )


def check_group_choices(arguments: list[str], config_dir: Path = CONFIG_DIR) -> None:
    """Exits with the list of valid options when a ``group=option`` argument names none of them.

    Hydra reports an unknown option of a nested group (``env=dmc/finger_spn``) without listing
    the available ones; this check runs before Hydra and does. Multirun sweeps are checked option
    by option (``algo=mtc,sac``); sweep functions (``choice(...)``, ``glob(...)``) are left to Hydra.

    Raises:
        ValueError: naming the argument, the unknown option and the available ones.
    """
    groups = {p.name for p in config_dir.iterdir() if p.is_dir()}
    for argument in arguments:
        group, _, value = argument.partition("=")
        if group not in groups or not value or "(" in value:
            continue
        known = available_options(group, config_dir)
        for option in value.split(","):
            if option not in known:
                raise ValueError(
                    f"{argument}: unknown {group} option {option!r}; available {group} options: "
                    f"{', '.join(known)}."
                )


def _is_int(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _is_real(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def _check(cfg: DictConfig, key: str, valid: Callable[[Any], bool], allowed: str) -> Any:
    value = OmegaConf.select(cfg, key)
    if not valid(value):
        raise ValueError(f"{key}={value!r} is not allowed: {key} must be {allowed}.")
    return value


def _positive_int(cfg: DictConfig, key: str) -> int:
    return _check(cfg, key, lambda v: _is_int(v) and v >= 1, "an integer >= 1")


def _non_negative_int(cfg: DictConfig, key: str) -> int:
    return _check(cfg, key, lambda v: _is_int(v) and v >= 0, "an integer >= 0")


def _positive_real(cfg: DictConfig, key: str) -> float:
    return _check(cfg, key, lambda v: _is_real(v) and v > 0, "a finite number > 0")


def _real_in(cfg: DictConfig, key: str, low: float, high: float, open_low: bool = False) -> float:
    bracket = "(" if open_low else "["
    return _check(
        cfg,
        key,
        lambda v: _is_real(v) and (low < v if open_low else low <= v) and v <= high,
        f"a number in {bracket}{low}, {high}]",
    )


def resolve_device(name: str) -> torch.device:
    """``auto``: CUDA when this machine has it, else the CPU; any other name as torch reads it."""
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    return torch.device(name)


def resolve_precision(name: str, device: torch.device) -> str:
    """``auto``: bf16 where bfloat16 is fast (CUDA with bf16, a CPU with AMX or AVX512-BF16), else fp32.

    On a CPU without hardware bfloat16 it is emulated and slower than float32 (see the README's
    speed section); any other name is returned as it is.
    """
    if name != "auto":
        return name
    if device.type == "cuda":
        return "bf16" if torch.cuda.is_bf16_supported() else "fp32"
    return "bf16" if device.type == "cpu" and cpu_has_native_bf16() else "fp32"


def check_device(name: str) -> None:
    """Refuses a device this machine does not have (``auto`` picks CUDA when there is one)."""
    if name == "auto":
        return
    try:
        device = torch.device(name)
    except (RuntimeError, TypeError):
        raise ValueError(f"device={name!r} is not a torch device; use auto, cpu, cuda or cuda:<index>.") from None
    if device.type == "cuda" and not torch.cuda.is_available():
        raise ValueError(f"device={name!r} asks for CUDA, which this machine does not have; use device=cpu or auto.")


def validate_config(cfg: DictConfig) -> None:
    """Checks every value of a training config; the first problem raises a ``ValueError``."""
    _check(cfg, "algo.preset", lambda v: v in PRESETS, f"one of {sorted(PRESETS)}")
    row = preset(cfg.algo.preset)
    pixels = env_suite(cfg.env.family).pixels
    if row.observation == "pixels" and not pixels:
        raise ValueError(
            f"algo={cfg.algo.name!r} trains a pixel trunk; env.family={cfg.env.family!r} observes "
            "states. Use a dmc_pixels task."
        )
    if row.observation == "states" and pixels:
        raise ValueError(f"algo={cfg.algo.name!r} reads states; {cfg.env.name} observes pixels.")
    _non_negative_int(cfg, "seed")
    _positive_int(cfg, "time_estimate_updates")
    _check(cfg, "threads", lambda v: v is None or (_is_int(v) and v >= 1), "null (torch's default) or an integer >= 1")
    for key in ("compile", "cudagraphs", "collector.parallel_envs", "replay.pin_memory", "algo.fixed_alpha"):
        _check(cfg, key, lambda v: isinstance(v, bool), "true or false")
    _check(cfg, "precision", lambda v: v in ("fp32", "bf16", "auto"), "fp32, bf16 or auto")
    _check(cfg, "compile_mode", lambda v: v in COMPILE_MODES, f"one of {list(COMPILE_MODES)}")
    check_device(cfg.device)
    if cfg.replay.pin_memory and resolve_device(cfg.device).type != "cuda":
        raise ValueError(f"replay.pin_memory=true pins batches for a CUDA device; device={cfg.device!r} is not one.")
    if cfg.cudagraphs and resolve_device(cfg.device).type != "cuda":
        raise ValueError(f"cudagraphs=true captures CUDA graphs; device={cfg.device!r} is not a CUDA device.")
    for key in ("env.episode_length", "env.batch_size", "replay.capacity", "collector.total_frames",
                "collector.frames_per_batch", "collector.num_envs", "eval.interval_frames", "eval.episodes",
                "checkpoint.interval_frames", "checkpoint.keep_last", "logger.interval_frames",
                "optim.target_update_interval", "optim.utd_ratio", "algo.history_length",
                "algo.trained_positions", "algo.policy_history",
                "network.latent_dim", "network.predictor_lstm_hidden"):
        _positive_int(cfg, key)
    _non_negative_int(cfg, "collector.init_random_frames")
    _check(cfg, "replay.prefetch", lambda v: v is None or (_is_int(v) and v >= 1), "null or an integer >= 1")
    _non_negative_int(cfg, "env.random_shift")
    for key in ("network.encoder_hidden", "network.critic_hidden", "network.predictor_mlp_hidden"):
        _check(cfg, key, lambda v: len(v) > 0 and all(_is_int(n) and n >= 1 for n in v), "a list of integers >= 1")
    # an empty list is a linear policy (RPC-Orig's)
    _check(cfg, "network.actor_hidden", lambda v: all(_is_int(n) and n >= 1 for n in v), "a list of integers >= 1")
    for key in ("optim.lr", "algo.entropy_init"):
        _positive_real(cfg, key)
    _real_in(cfg, "optim.tau", 0.0, 1.0, open_low=True)
    _real_in(cfg, "algo.gamma", 0.0, 1.0)
    if row.regularised:
        if cfg.algo.fixed_alpha:
            _check(cfg, "algo.alpha_init", lambda v: _is_real(v) and v >= 0, "a finite number >= 0")
        else:
            _positive_real(cfg, "algo.alpha_init")
        _positive_real(cfg, "algo.alpha_lr")
        _check(cfg, "algo.bound_weight", _is_real, "a finite number")  # the loss says which
        _check(cfg, "algo.target_bound", _is_real, "a finite number")
    backend = _check(cfg, "logger.backend", lambda v: v in LOGGER_PACKAGES, f"one of {list(LOGGER_PACKAGES)}")
    package = LOGGER_PACKAGES[backend]
    if package is not None and importlib.util.find_spec(package) is None:
        raise ValueError(f"logger.backend={backend!r} needs the {package!r} package: pip install {package}.")
    _check_perturbation(cfg)
    _check_preset(cfg)
    _check_policy_history(cfg)
    _check_consistency(cfg)
    _check_loss(cfg)


def _check_perturbation(cfg: DictConfig) -> None:
    """Each ``perturbation.<key>`` alone (so that an error names its key), then all of them together.

    An error only the combination raises (a duration of 0 for a perturbation that is on) names
    the keys without which it goes away.
    """
    perturbation = OmegaConf.to_container(cfg.perturbation, resolve=True)
    for key, value in perturbation.items():
        if key not in PERTURBATION_SETTINGS:
            known = ", ".join(PERTURBATION_SETTINGS)
            raise ValueError(f"perturbation.{key}={value!r}: not a perturbation; known: {known}.")
        with naming(f"perturbation.{key}", value):
            Perturbation(**{key: value})
    try:
        Perturbation(**perturbation)
    except (TypeError, ValueError) as error:
        involved = [key for key in perturbation if _builds_without(perturbation, key)]
        named = ", ".join(f"perturbation.{key}={perturbation[key]!r}" for key in involved)
        raise ValueError(f"{named or f'perturbation={perturbation!r}'}: {error}") from error


def _check_loss(cfg: DictConfig) -> None:
    """Builds the evaluation env, the networks and the loss as the run does: the loss's refusal of
    an argument names its ``algo`` key, any other refusal the algo."""
    cfg = OmegaConf.merge(cfg, {"precision": resolve_precision(cfg.precision, resolve_device(cfg.device))})
    quiet = logging.root.manager.disable
    logging.disable(logging.INFO)  # the libraries' notes (dm_control's OpenGL backend): the run's first line names its folder
    env = None
    try:
        env = make_task_env(cfg, cfg.seed, train=False)
        make_loss_module(cfg, make_network_spec(cfg, env).build(env.action_spec_unbatched), env)
    except ArgumentError as error:
        raise ValueError(error.message({**{key: f"algo.{key}" for key in cfg.algo}, "preset": f"algo={cfg.algo.name!r}"})) from error
    except TypeError as error:
        raise ValueError(f"algo={cfg.algo.name!r}: {error}") from error
    finally:
        logging.disable(quiet)
        if env is not None:
            env.close()


def _builds_without(perturbation: dict[str, Any], key: str) -> bool:
    """Whether ``perturbation`` builds with ``key`` left at its default."""
    try:
        Perturbation(**{k: v for k, v in perturbation.items() if k != key})
    except (TypeError, ValueError):
        return False
    return True


def _check_preset(cfg: DictConfig) -> None:
    """What the algo's preset fixes: its loss arguments, its temperature, the groups in ``algo.fixes``."""
    name = cfg.algo.name
    row = preset(cfg.algo.preset)
    for key, value in row.fixes.items():
        _check(cfg, f"algo.{key}", lambda v, fixed=value: v == fixed, f"{value!r}, which algo={name!r} fixes")
    if cfg.algo.get("fixes") is None:
        return
    fixes = OmegaConf.to_container(cfg.algo.fixes, resolve=True)
    refused = [
        f"{key}={value!r} ({name} uses {fixed!r})"
        for key, fixed in flatten(fixes).items()
        if (value := _selected(cfg, key)) != fixed
    ]
    if refused:
        raise ValueError(
            f"algo={name!r} trains with its own {' and '.join(fixes)} settings (algo.fixes); refused: "
            f"{', '.join(refused)}. Drop these overrides."
        )


def _check_policy_history(cfg: DictConfig) -> None:
    """``algo.policy_history`` > 1: states, and episodes that long (the loss refuses it for an
    algo without a history policy)."""
    history = cfg.algo.policy_history
    if history == 1:
        return
    key = f"algo.policy_history={history}"
    if env_suite(cfg.env.family).pixels:
        raise ValueError(
            f"{key}: {cfg.env.name} observes pixels, already a stack of frames; history policies "
            "read state vectors. Use algo.policy_history=1."
        )
    if history > cfg.env.episode_length:
        raise ValueError(
            f"{key} is longer than an episode of {cfg.env.name} "
            f"(env.episode_length={cfg.env.episode_length})."
        )


def flatten(node: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    """``{"network": {"latent_dim": 10}, "perturbation": {}}`` -> ``{"network.latent_dim": 10, "perturbation": {}}``."""
    flat: dict[str, Any] = {}
    for key, value in node.items():
        if isinstance(value, dict) and value:
            flat.update(flatten(value, f"{prefix}{key}."))
        else:
            flat[f"{prefix}{key}"] = value
    return flat


def _selected(cfg: DictConfig, key: str) -> Any:
    """The plain value of ``key`` (lists as lists), ``None`` where the config has none."""
    value = OmegaConf.select(cfg, key)
    return OmegaConf.to_container(value, resolve=True) if OmegaConf.is_config(value) else value


def _multiples_near(key: str, value: int, step: int) -> str:
    """``key=<multiple of step below value> or key=<the one above>`` (the one above alone for none below)."""
    below, above = value // step * step, (value // step + 1) * step
    return f"{key}={below} or {key}={above}" if below > 0 else f"{key}={above}"


def _check_consistency(cfg: DictConfig) -> None:
    if cfg.env.batch_size % cfg.algo.trained_positions:
        raise ValueError(
            f"env.batch_size={cfg.env.batch_size} transitions per update is not a multiple of "
            f"algo.trained_positions={cfg.algo.trained_positions}, the transitions each slice trains."
        )
    history = cfg.algo.history_length
    if history > cfg.env.episode_length:
        raise ValueError(
            f"algo.history_length={history} is longer than an episode of {cfg.env.name} "
            f"(env.episode_length={cfg.env.episode_length})."
        )
    slice_length = history + cfg.algo.trained_positions - 1
    needed = cfg.env.batch_size // cfg.algo.trained_positions * slice_length
    if needed > cfg.replay.capacity:
        raise ValueError(
            f"a batch of env.batch_size={cfg.env.batch_size} transitions in slices of {slice_length} "
            f"steps needs {needed} stored transitions, more than replay.capacity={cfg.replay.capacity}."
        )
    step, envs = cfg.collector.frames_per_batch, cfg.collector.num_envs
    if step % envs:
        raise ValueError(
            f"collector.frames_per_batch={step} is not a multiple of collector.num_envs={envs}: "
            f"each batch holds the same number of steps of every env; use "
            f"{_multiples_near('collector.frames_per_batch', step, envs)} (its default is num_envs)."
        )
    for name in ("collector.total_frames", "collector.init_random_frames", "eval.interval_frames",
                 "checkpoint.interval_frames", "logger.interval_frames"):
        value = OmegaConf.select(cfg, name)
        if value % step:
            raise ValueError(
                f"{name}={value} is not a multiple of collector.frames_per_batch={step}: the "
                f"collector reports frames in batches of that size; use "
                f"{_multiples_near(name, value, step)}."
            )
    if cfg.collector.init_random_frames < slice_length:
        raise ValueError(
            f"collector.init_random_frames={cfg.collector.init_random_frames} must be at least "
            f"the slice length {slice_length} (algo.history_length + algo.trained_positions - 1) "
            "before the first slice can be sampled."
        )

"""Helpers of ``mtc_sac.py``: config validation, run folder and resume, builders from the config."""

from __future__ import annotations

import os
import random
import shutil
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf
from tensordict import TensorDictBase
from torchrl.data import TensorDictReplayBuffer
from torchrl.envs import EnvBase
from torchrl.objectives import LossModule, SACLoss

from torchrl_mtc.data import make_slice_replay_buffer
from torchrl_mtc.data.pixel_replay import make_pixel_slice_replay_buffer
from torchrl_mtc.modules import MTCNetworks, make_mtc_networks
from torchrl_mtc.modules.pixels import (
    RandomShiftTransform,
    make_pixel_mtc_networks,
    pixel_parameter_groups,
)
from torchrl_mtc.objectives import MTCLoss, loss_parameter_groups, make_loss
from torchrl_mtc.training import (
    ENV_FAMILIES,
    CheckpointManager,
    MetricsCSV,
    make_env,
    observation_dim,
    rng_state,
    save_policy,
    set_rng_state,
)

# Launchers such as submitit run each job in a fresh interpreter that unpickles it and imports
# the recipes' helper modules; it inherits this environment, so their folder goes on its path.
os.environ["PYTHONPATH"] = os.pathsep.join(
    path for path in (str(Path(__file__).resolve().parent), os.environ.get("PYTHONPATH")) if path
)


CHECKPOINT_FORMAT = "torchrl-mtc-checkpoint"
CONFIG_FILE = "config.yaml"
OVERRIDES_FILE = "overrides.yaml"
# Keys that may differ between a run and its resumption.
RESUMABLE_DIFFERENCES = ("resume", "device", "compile", "threads", "logger", "collector.total_frames")
LOGGED_DIAGNOSTICS = (
    "alpha",
    "beta",
    "bound",
    "bound_state",
    "bound_action",
    "entropy",
    "q_value",
    "q_target",
    "q_target_std",
    "predictor_nll",
)
MTC_LOSS_KEYS = MTCLoss.loss_keys
# TorchRL's SACLoss names the temperature "alpha"; the run logs it as MTC's "beta".
SAC_RENAMES = {"loss_alpha": "loss_entropy", "alpha": "beta"}
METRIC_COLUMNS = (
    "frames",
    "updates",
    "time_s",
    "fps",
    "train_return",
    "eval_return",
    "eval_return_std",
    "eval_success",
    *MTC_LOSS_KEYS,
    *LOGGED_DIAGNOSTICS,
)


OmegaConf.register_new_resolver("run_dir", lambda resume, default: resume or default, replace=True)

CONFIG_DIR = Path(__file__).resolve().parents[1] / "configs"


def available_options(group: str, config_dir: Path = CONFIG_DIR) -> list[str]:
    """The options of a config group, e.g. ``dmc/finger_spin`` for ``env``."""
    root = config_dir / group
    return sorted(str(p.relative_to(root).with_suffix("")) for p in root.rglob("*.yaml"))


def check_group_choices(arguments: list[str], config_dir: Path = CONFIG_DIR) -> None:
    """Exits with the list of valid options when a ``group=option`` argument names none of them.

    Hydra reports an unknown option of a nested group (``env=dmc/finger_spn``) without listing
    the available ones; this check runs before Hydra and does.
    """
    groups = {p.name for p in config_dir.iterdir() if p.is_dir()}
    for argument in arguments:
        group, _, option = argument.partition("=")
        if group in groups and option and option not in available_options(group, config_dir):
            options = ", ".join(available_options(group, config_dir))
            raise SystemExit(f"Unknown {group} {option!r}. Available {group} options: {options}")


# ----------------------------------------------------------------------------- validation
def validate_config(cfg: DictConfig) -> None:
    """Checks the config before any work; each problem gets one clear ``ValueError``."""
    if cfg.env.family not in ENV_FAMILIES:
        raise ValueError(f"env.family={cfg.env.family!r} is unknown; choose one of {list(ENV_FAMILIES)}.")
    history = cfg.algo.history_length
    if history > cfg.env.episode_length:
        raise ValueError(
            f"algo.history_length={history} is longer than an episode of {cfg.env.name} "
            f"(env.episode_length={cfg.env.episode_length})."
        )
    batch_size = cfg.env.batch_size
    if not isinstance(batch_size, int) or batch_size < 1:
        raise ValueError(f"env.batch_size must be a positive integer (slices per batch), got {batch_size!r}.")
    needed = batch_size * history
    if needed > cfg.replay.capacity:
        raise ValueError(
            f"a batch of env.batch_size={batch_size} slices of algo.history_length={history} "
            f"needs {needed} stored transitions, more than replay.capacity={cfg.replay.capacity}."
        )
    step = cfg.collector.frames_per_batch
    for name in ("collector.total_frames", "collector.init_random_frames", "eval.interval_frames",
                 "checkpoint.interval_frames", "logger.interval_frames"):
        value = OmegaConf.select(cfg, name)
        if value % step:
            raise ValueError(
                f"{name}={value} is not a multiple of collector.frames_per_batch={step}: "
                "the collector reports frames in batches of that size."
            )
    if cfg.collector.init_random_frames < history:
        raise ValueError(
            f"collector.init_random_frames={cfg.collector.init_random_frames} must be at least "
            f"algo.history_length={history} before the first slice can be sampled."
        )


def _flatten(cfg: DictConfig) -> dict[str, Any]:
    flat: dict[str, Any] = {}

    def walk(node: Any, prefix: str) -> None:
        if isinstance(node, dict):
            for key, value in node.items():
                walk(value, f"{prefix}.{key}" if prefix else str(key))
        else:
            flat[prefix] = node

    walk(OmegaConf.to_container(cfg, resolve=True), "")
    return flat


def config_differences(saved: DictConfig, current: DictConfig) -> list[str]:
    """Keys whose values differ (``RESUMABLE_DIFFERENCES`` excepted), as ``key: saved -> current``."""
    old, new = _flatten(saved), _flatten(current)
    differences = []
    for key in sorted(set(old) | set(new)):
        if any(key == allowed or key.startswith(allowed + ".") for allowed in RESUMABLE_DIFFERENCES):
            continue
        if old.get(key, "<missing>") != new.get(key, "<missing>"):
            differences.append(f"{key}: {old.get(key, '<missing>')!r} -> {new.get(key, '<missing>')!r}")
    return differences


# ----------------------------------------------------------------------------- run folder
def prepare_run(cfg: DictConfig) -> tuple[DictConfig, Path]:
    """Validates the config and returns ``(config, run folder)``.

    A new run writes its resolved config into a new folder. ``resume=<folder>`` alone continues
    that run with its saved config; with more overrides the composed config must equal the saved
    one (``RESUMABLE_DIFFERENCES`` excepted), or a ``ValueError`` lists the differences.
    """
    overrides = list(HydraConfig.get().overrides.task)
    if cfg.resume:
        run_dir = Path(cfg.resume)
        saved_path = run_dir / CONFIG_FILE
        if not saved_path.exists():
            raise ValueError(f"resume={cfg.resume!r} is not a training run folder: {saved_path} does not exist.")
        saved = OmegaConf.load(saved_path)
        if all(o.startswith(("resume=", "device=", "compile=", "threads=", "collector.total_frames=")) for o in overrides):
            merged = OmegaConf.merge(
                saved, {"resume": cfg.resume, "device": cfg.device, "compile": cfg.compile, "threads": cfg.threads}
            )
            if any(o.startswith("collector.total_frames=") for o in overrides):
                merged.collector.total_frames = cfg.collector.total_frames
            cfg = merged
        differences = config_differences(saved, cfg)
        if differences:
            saved_overrides = OmegaConf.load(run_dir / OVERRIDES_FILE) if (run_dir / OVERRIDES_FILE).exists() else []
            raise ValueError(
                f"resume={cfg.resume!r} was trained with another configuration; differences:\n  "
                + "\n  ".join(differences)
                + f"\nResume it with its own settings: python recipes/mtc_sac.py resume={cfg.resume}"
                + (f" (it was started with: {' '.join(saved_overrides)})" if saved_overrides else "")
            )
        validate_config(cfg)
        return cfg, run_dir
    validate_config(cfg)
    run_dir = Path(HydraConfig.get().runtime.output_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    OmegaConf.save(cfg, run_dir / CONFIG_FILE, resolve=True)
    OmegaConf.save(OmegaConf.create(overrides), run_dir / OVERRIDES_FILE)
    return cfg, run_dir


def resolve_device(name: str) -> torch.device:
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    return torch.device(name)


def seed_everything(seed: int) -> None:
    torch.manual_seed(seed)
    np.random.seed(seed)
    random.seed(seed)


# ----------------------------------------------------------------------------- builders
def _perturbation(cfg: DictConfig) -> dict[str, Any]:
    values = OmegaConf.to_container(cfg.perturbation, resolve=True)
    return {key: value for key, value in values.items() if value not in (None, 0, 0.0)}


def uses_pixels(cfg: DictConfig) -> bool:
    return cfg.env.family == "dmc_pixels"


def make_task_env(cfg: DictConfig, seed: int, *, train: bool, device: torch.device | str = "cpu") -> EnvBase:
    """The training env (with the configured perturbations) or the clean evaluation env."""
    pixels = cfg.env.get("pixels") or {}
    return make_env(
        cfg.env.family,
        cfg.env.task,
        seed,
        domain=cfg.env.domain,
        episode_length=cfg.env.episode_length,
        perturbation=_perturbation(cfg) if train else None,
        frame_stack=pixels.get("frame_stack", 3),
        action_repeat=pixels.get("action_repeat"),
        device=device,
    )


def pixel_trunk_arguments(cfg: DictConfig) -> dict[str, int]:
    """The SAC-AE trunk's sizes of a pixel task (``env.pixels``)."""
    pixels = cfg.env.pixels
    return {
        "frame_stack": pixels.frame_stack,
        "feature_dim": pixels.feature_dim,
        "num_conv_layers": pixels.num_conv_layers,
        "num_filters": pixels.num_filters,
        "image_size": pixels.image_size,
    }


def make_networks(cfg: DictConfig, env: EnvBase, device: torch.device) -> MTCNetworks:
    net, algo = cfg.network, cfg.algo
    regularised = algo.preset != "sac"
    sizes = {
        "latent_dim": net.latent_dim,
        "encoder_hidden": tuple(net.encoder_hidden),
        "actor_hidden": tuple(net.actor_hidden),
        "critic_hidden": tuple(net.critic_hidden),
        "predictor_lstm_hidden": net.predictor_lstm_hidden,
        "predictor_mlp_hidden": tuple(net.predictor_mlp_hidden),
        "dynamics_predictor": regularised,
        "action_predictor": regularised and algo.bound_weight > 0,
    }
    if uses_pixels(cfg):
        networks = make_pixel_mtc_networks(env.action_spec, **sizes, **pixel_trunk_arguments(cfg))
    else:
        networks = make_mtc_networks(observation_dim(env), env.action_spec, **sizes)
    return networks.to(device)


def make_loss_module(cfg: DictConfig, networks: MTCNetworks, env: EnvBase) -> LossModule:
    algo = cfg.algo
    arguments = {key: algo[key] for key in algo if key not in ("name", "preset", "alpha_lr")}
    arguments["action_spec"] = env.action_spec
    return make_loss(algo.preset, networks, **arguments)


def optimizer_groups(loss: LossModule, networks: MTCNetworks, cfg: DictConfig) -> dict[str, list]:
    """Parameters per loss key; a pixel trunk is stepped with the critic that trains it."""
    groups = loss_parameter_groups(loss)
    if uses_pixels(cfg):
        groups = pixel_parameter_groups(groups, networks.encoder.trunk.trunk)
    return groups


def make_replay(cfg: DictConfig, device: torch.device) -> TensorDictReplayBuffer:
    if uses_pixels(cfg):
        return make_pixel_slice_replay_buffer(
            cfg.replay.capacity,
            cfg.algo.history_length,
            cfg.env.batch_size,
            frame_stack=cfg.env.pixels.frame_stack,
            scratch_dir=cfg.replay.scratch_dir,
            augmentation=RandomShiftTransform(pad=cfg.env.pixels.random_shift),
            device=device,
        )
    return make_slice_replay_buffer(
        cfg.replay.capacity,
        cfg.algo.history_length,
        cfg.env.batch_size,
        scratch_dir=cfg.replay.scratch_dir,
        device=device,
    )


def loss_stats(loss: LossModule, out: TensorDictBase) -> dict[str, float]:
    """The loss output as the run's metric names (``SACLoss``'s temperature is logged as beta)."""
    renames = SAC_RENAMES if isinstance(loss, SACLoss) else {}
    return {renames.get(key, key): value.item() for key, value in out.items() if value.numel() == 1}


# ----------------------------------------------------------------------------- progress
@dataclass
class Progress:
    """Counters of a run; saved with every checkpoint."""

    frames: int = 0
    updates: int = 0
    traj_offset: int = 0
    last_eval_return: float | None = None
    elapsed_before: float = 0.0
    started: float = field(default_factory=time.perf_counter)
    frames_at_start: int = 0
    train_returns: list[float] = field(default_factory=list)
    stat_sums: dict[str, float] = field(default_factory=dict)
    stat_count: int = 0

    def add_stats(self, stats: dict[str, float]) -> None:
        for key, value in stats.items():
            self.stat_sums[key] = self.stat_sums.get(key, 0.0) + value
        self.stat_count += 1

    def pop_row(self) -> dict[str, Any]:
        """The averaged statistics since the previous row, then resets them."""
        elapsed = time.perf_counter() - self.started
        row: dict[str, Any] = {
            "frames": self.frames,
            "updates": self.updates,
            "time_s": round(self.elapsed_before + elapsed, 3),
            "fps": round((self.frames - self.frames_at_start) / max(elapsed, 1e-9), 2),
        }
        if self.train_returns:
            row["train_return"] = float(np.mean(self.train_returns))
        row.update({k: v / self.stat_count for k, v in self.stat_sums.items() if k in METRIC_COLUMNS})
        self.train_returns, self.stat_sums, self.stat_count = [], {}, 0
        return row


def label_trajectories(batch: TensorDictBase, progress: Progress) -> TensorDictBase:
    """Offsets the collector's trajectory ids so that a resumed collector's ids never repeat."""
    batch = batch.reshape(-1)
    key = ("collector", "traj_ids")
    batch.set(key, batch.get(key) + progress.traj_offset)
    return batch


def record_episodes(batch: TensorDictBase, progress: Progress) -> None:
    done = batch["next", "done"].squeeze(-1)
    if done.any():
        progress.train_returns.extend(batch["next", "episode_reward"][done].squeeze(-1).tolist())


# ----------------------------------------------------------------------------- checkpoints
def save_final_policy(run_dir: Path, cfg: DictConfig, networks: MTCNetworks, env: EnvBase) -> Path:
    key = networks.encoder.in_keys[0]
    return save_policy(
        run_dir / "policy.pt",
        networks,
        observation_shape=env.observation_spec[key].shape,
        encoder_hidden=cfg.network.encoder_hidden,
        actor_hidden=cfg.network.actor_hidden,
        pixel_trunk=pixel_trunk_arguments(cfg) if uses_pixels(cfg) else None,
        metadata={"task": cfg.env.name, "family": cfg.env.family, "algo": cfg.algo.name, "seed": cfg.seed},
    )


def save_checkpoint(
    checkpoints: CheckpointManager,
    cfg: DictConfig,
    progress: Progress,
    loss: LossModule,
    optimizers: dict[str, torch.optim.Optimizer],
    replay: TensorDictReplayBuffer,
    last_traj_id: int,
) -> Path:
    """Writes the replay dump (optional), then the checkpoint; old dumps go after."""
    directory = checkpoints.directory
    directory.mkdir(parents=True, exist_ok=True)
    replay_name = None
    if cfg.checkpoint.save_replay:
        replay_name = f"replay_{progress.frames:012d}"
        tmp = directory / f".{replay_name}.tmp"
        shutil.rmtree(tmp, ignore_errors=True)
        replay.dumps(tmp)
        os.replace(tmp, directory / replay_name)
    state = {
        "format": CHECKPOINT_FORMAT,
        "config": OmegaConf.to_yaml(cfg, resolve=True),
        "frames": progress.frames,
        "updates": progress.updates,
        "traj_offset": last_traj_id + 1,
        "last_eval_return": progress.last_eval_return,
        "elapsed_s": progress.elapsed_before + time.perf_counter() - progress.started,
        "loss": loss.state_dict(),
        "optimizers": {key: optimizer.state_dict() for key, optimizer in optimizers.items()},
        "rng": rng_state(),
        "replay": replay_name,
    }
    path = checkpoints.save(state, progress.frames)
    for old in directory.glob("replay_*"):
        if old.name != replay_name:
            shutil.rmtree(old, ignore_errors=True)
    return path


def restore_checkpoint(
    checkpoints: CheckpointManager,
    cfg: DictConfig,
    loss: LossModule,
    optimizers: dict[str, torch.optim.Optimizer],
    replay: TensorDictReplayBuffer,
    metrics: MetricsCSV,
) -> Progress:
    """Loads the latest checkpoint of a run (if any) into the given objects."""
    for leftover in checkpoints.directory.glob(".*.tmp"):
        shutil.rmtree(leftover, ignore_errors=True) if leftover.is_dir() else leftover.unlink()
    state = checkpoints.load_latest()
    if state is None:
        metrics.truncate_after(0)
        return Progress()
    if state.get("format") != CHECKPOINT_FORMAT:
        raise ValueError(f"{checkpoints.latest()} is not a torchrl-mtc training checkpoint.")
    differences = config_differences(OmegaConf.create(state["config"]), cfg)
    if differences:
        raise ValueError(
            f"{checkpoints.latest()} comes from another configuration; differences:\n  " + "\n  ".join(differences)
        )
    loss.load_state_dict(state["loss"])
    for key, optimizer in optimizers.items():
        optimizer.load_state_dict(state["optimizers"][key])
    set_rng_state(state["rng"])
    if state["replay"] is not None and (checkpoints.directory / state["replay"]).is_dir():
        replay.loads(checkpoints.directory / state["replay"])
    metrics.truncate_after(state["frames"])
    progress = Progress(
        frames=state["frames"],
        updates=state["updates"],
        traj_offset=state["traj_offset"],
        last_eval_return=state["last_eval_return"],
        elapsed_before=state["elapsed_s"],
    )
    progress.frames_at_start = progress.frames
    return progress

"""What ``mtc_sac.py`` trains with, built from its config and restored from the run folder's
last checkpoint: envs, networks, loss, optimizers, replay, the update step and the run's
records (metrics, logger, checkpoints)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
from mtc_sac_utils import (
    loss_autocast,
    make_logger,
    make_loss_module,
    make_network_spec,
    make_replay,
    make_task_env,
    metric_tag,
    policy_metadata,
    seed_everything,
)
from omegaconf import DictConfig, OmegaConf
from run_config import resolve_device
from run_folder import RunFolder, config_differences
from torchrl.collectors import Collector
from torchrl.objectives import SoftUpdate

from torchrl_mtc.data import unread_policy_entries
from torchrl_mtc.envs import concatenated_observation_keys
from torchrl_mtc.evaluation import run_episodes
from torchrl_mtc.objectives import (
    AuxiliaryPixelSACLoss,
    TrunkSoftUpdate,
    loss_parameter_groups,
    preset,
)
from torchrl_mtc.training import (
    RUN_COLUMNS,
    CheckpointManager,
    MetricsCSV,
    UpdateStep,
    loss_stats,
    make_collector,
    make_optimizers,
    plot_learning_curve,
    policy_payload,
    restore_checkpoint,
    save_checkpoint,
    save_policy,
)


class TrainingRun:
    """One run of ``mtc_sac.py``: its parts, built from ``cfg`` with the folder's last checkpoint
    restored, and the steps its training loop takes."""

    def __init__(self, cfg: DictConfig, folder: RunFolder) -> None:
        self.cfg, self.folder = cfg, folder
        self.device = resolve_device(cfg.device)
        if cfg.threads:
            torch.set_num_threads(cfg.threads)
        seed_everything(cfg.seed)
        self.train_env = make_task_env(cfg, cfg.seed, train=True)
        self.eval_env = make_task_env(cfg, cfg.seed + 10_000, train=False, device=self.device)
        self.spec = make_network_spec(cfg, self.train_env)
        # what the policy files record: the entries its observation concatenates, in order
        self.observation_keys = concatenated_observation_keys(self.eval_env, self.spec.observation_key)
        self.networks = self.spec.build(self.train_env.action_spec_unbatched).to(self.device)
        self.loss = make_loss_module(cfg, self.networks, self.train_env)
        self.optimizers = make_optimizers(
            loss_parameter_groups(self.loss), cfg.optim.lr, cfg.algo.get("alpha_lr"), capturable=cfg.cudagraphs
        )
        # the replay keeps only what the loss reads: not the actor's latents, Gaussian and log-prob
        self.replay = make_replay(cfg, self.spec, self.device, unread_policy_entries(self.networks.actor, self.loss))
        self.checkpoints = CheckpointManager(folder.path / "checkpoints", cfg.checkpoint.keep_last)
        algo = preset(cfg.algo.preset)
        self.metric_names = algo.metric_names  # the loss's output keys a run logs under other names
        self.metrics = MetricsCSV(folder.path / "metrics.csv", (*RUN_COLUMNS, *algo.metric_columns(self.loss)))
        self.logger = make_logger(cfg, folder.path)
        # resolved once, as every checkpoint saves it: a resume compares it with its own
        self.config_yaml = OmegaConf.to_yaml(cfg, resolve=True)
        self.progress = restore_checkpoint(
            self.checkpoints,
            loss=self.loss,
            optimizers=self.optimizers,
            replay=self.replay,
            metrics=self.metrics,
            check_config=self._check_config,
        )
        folder.record_start(cfg, self.progress.frames)
        self.train_env.set_seed(cfg.seed + self.progress.frames)  # a resumed run continues on fresh episodes
        target_update = TrunkSoftUpdate if isinstance(self.loss, AuxiliaryPixelSACLoss) else SoftUpdate
        self.update_step = UpdateStep(
            self.loss,
            self.optimizers,
            target_update(self.loss, tau=cfg.optim.tau),
            cfg.optim.target_update_interval,
            compile=cfg.compile,
            compile_mode=cfg.compile_mode,
            cudagraphs=cfg.cudagraphs,
            autocast=loss_autocast(cfg),
        )
        self.update_step.calls = self.progress.updates

    def _check_config(self, saved: str, path: Path) -> None:
        differences = config_differences(OmegaConf.create(saved), self.cfg)
        if differences:
            raise ValueError(f"{path} comes from another configuration; differences: {'; '.join(differences)}.")

    def collector(self) -> Collector:
        """The collector of the frames still to train, random ones first while the replay fills."""
        cfg, frames = self.cfg, self.progress.frames
        return make_collector(
            self.train_env,
            self.networks.actor,
            total_frames=cfg.collector.total_frames - frames,
            frames_per_batch=cfg.collector.frames_per_batch,
            init_random_frames=max(0, cfg.collector.init_random_frames - frames),
            policy_device=self.device,
        )

    def update(self) -> dict[str, float]:
        """One update on a replay sample; its losses and diagnostics."""
        out = self.update_step(self.replay.sample())
        self.progress.updates = self.update_step.calls
        return loss_stats(out, self.metric_names)

    def log(self, row: dict[str, float]) -> None:
        self.metrics.append(row)
        if self.logger is not None:
            for key, value in row.items():
                if key != "frames":  # the step of every value
                    self.logger.log_scalar(metric_tag(key), value, step=self.progress.frames)

    def evaluate(self) -> None:
        """Runs the evaluation episodes and logs their returns with the row so far."""
        cfg = self.cfg
        episodes = run_episodes(self.networks.actor, self.eval_env, cfg.eval.episodes, cfg.env.episode_length)
        self.progress.last_eval_return = float(np.mean(episodes.returns))
        row = self.progress.pop_row()
        row.update(eval_return=self.progress.last_eval_return, eval_return_std=float(np.std(episodes.returns)))
        if episodes.success is not None:
            row["eval_success"] = float(np.mean(episodes.success))
        self.log(row)

    def checkpoint(self) -> None:
        save_checkpoint(
            self.checkpoints,
            self.progress,
            config=self.config_yaml,
            loss=self.loss,
            optimizers=self.optimizers,
            replay=self.replay if self.cfg.checkpoint.save_replay else None,
            policy=policy_payload(self.spec, self.networks.actor, self.train_env.action_spec_unbatched,
                                  policy_metadata(self.cfg), observation_keys=self.observation_keys),
        )

    def stop(self) -> None:
        """Checkpoints the frames trained since the last checkpoint and releases the run folder."""
        if self.checkpoints.latest_frames() < self.progress.frames:
            self.checkpoint()
        self.folder.lock.release()

    def resume_line(self, *, interrupted_again: bool = False) -> str:
        """What an interrupted run says: the frame it stopped at and how to resume it (and, when
        a second signal cut the checkpoint short, the frame the resume continues from)."""
        line = (
            f"interrupted at frame {self.progress.frames}; resume with: python recipes/mtc_sac.py "
            f"resume={self.folder.path}"
        )
        resumed_from = self.checkpoints.latest_frames()
        if interrupted_again and resumed_from < self.progress.frames:
            line += f" (it continues from frame {resumed_from}, the last checkpoint)"
        return line

    def finish(self) -> None:
        """Writes ``policy.pt`` and ``learning_curve.png`` and releases the run folder."""
        cfg, path = self.cfg, self.folder.path
        save_policy(path / "policy.pt", self.spec, self.networks.actor, self.train_env.action_spec_unbatched,
                    policy_metadata(cfg), observation_keys=self.observation_keys)
        plot_learning_curve(
            path / "metrics.csv",
            path / "learning_curve.png",
            title=cfg.run_name,
            target_bound=cfg.algo.target_bound if preset(cfg.algo.preset).regularised else None,
        )
        self.folder.lock.release()

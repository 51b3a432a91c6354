"""Train MTC-SAC (You et al., ICML 2025) or an ablation on one task.

    python recipes/mtc_sac.py env=dmc/finger_spin                  # the paper's settings
    python recipes/mtc_sac.py env=dmc/walker_walk algo=sac network=small
    python recipes/mtc_sac.py resume=runs/<run folder>              # continue a stopped run

The run folder holds config.yaml, provenance.yaml, metrics.csv, learning_curve.png, checkpoints/
and policy.pt.
"""

from __future__ import annotations

import sys

import hydra
import numpy as np
import torch
from mtc_sac_utils import (
    loss_autocast,
    make_logger,
    make_loss_module,
    make_network_spec,
    make_replay,
    make_task_env,
    policy_metadata,
    seed_everything,
)
from omegaconf import DictConfig, OmegaConf
from run_config import check_group_choices, config_errors, resolve_device
from run_folder import config_differences, prepare_run
from torchrl.objectives import SoftUpdate
from tqdm import tqdm

from torchrl_mtc.data import unread_policy_entries
from torchrl_mtc.evaluation import run_episodes
from torchrl_mtc.objectives import (
    UNREGULARISED_PRESETS,
    AuxiliaryPixelSACLoss,
    TrunkSoftUpdate,
    loss_parameter_groups,
)
from torchrl_mtc.training import (
    METRIC_COLUMNS,
    CheckpointManager,
    MetricsCSV,
    RunTimeEstimate,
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


@hydra.main(config_path="../configs", config_name="config", version_base="1.3")
def main(cfg: DictConfig) -> None:
    # everything read or built from the config: a bad value exits with its one-line message
    with config_errors():
        cfg, run = prepare_run(cfg)
        run_dir = run.path
        device = resolve_device(cfg.device)
        if cfg.threads:
            torch.set_num_threads(cfg.threads)
        seed_everything(cfg.seed)

        train_env = make_task_env(cfg, cfg.seed, train=True)
        eval_env = make_task_env(cfg, cfg.seed + 10_000, train=False, device=device)
        spec = make_network_spec(cfg, train_env)
        networks = spec.build(train_env.action_spec_unbatched).to(device)
        loss = make_loss_module(cfg, networks, train_env)
        optimizers = make_optimizers(
            loss_parameter_groups(loss), cfg.optim.lr, cfg.algo.get("alpha_lr"), capturable=cfg.cudagraphs
        )
        # the replay keeps only what the loss reads: not the actor's latents, Gaussian and log-prob
        replay = make_replay(cfg, spec, device, unread_policy_entries(networks.actor, loss))
        checkpoints = CheckpointManager(run_dir / "checkpoints", cfg.checkpoint.keep_last)
        metrics = MetricsCSV(run_dir / "metrics.csv", METRIC_COLUMNS)
        logger = make_logger(cfg, run_dir)
        config_yaml = OmegaConf.to_yaml(cfg, resolve=True)

        def check_config(saved: str, path) -> None:
            differences = config_differences(OmegaConf.create(saved), cfg)
            if differences:
                raise ValueError(f"{path} comes from another configuration; differences: {'; '.join(differences)}.")

        progress = restore_checkpoint(
            checkpoints, loss=loss, optimizers=optimizers, replay=replay, metrics=metrics, check_config=check_config
        )
        run.record_start(cfg, progress.frames)
        train_env.set_seed(cfg.seed + progress.frames)  # a resumed run continues on fresh episodes
        update_step = UpdateStep(
            loss,
            optimizers,
            (TrunkSoftUpdate if isinstance(loss, AuxiliaryPixelSACLoss) else SoftUpdate)(loss, tau=cfg.optim.tau),
            cfg.optim.target_update_interval,
            compile=cfg.compile,
            compile_mode=cfg.compile_mode,
            cudagraphs=cfg.cudagraphs,
            autocast=loss_autocast(cfg),
        )
        update_step.calls = progress.updates

    def update() -> dict[str, float]:
        out = update_step(replay.sample())
        progress.updates = update_step.calls
        return loss_stats(loss, out)

    def log_row(row: dict) -> None:
        metrics.append(row)
        if logger is not None:
            for key, value in row.items():
                logger.log_scalar(key, value, step=progress.frames)

    def run_evaluation() -> None:
        episodes = run_episodes(networks.actor, eval_env, cfg.eval.episodes, cfg.env.episode_length)
        progress.last_eval_return = float(np.mean(episodes.returns))
        row = progress.pop_row()
        row.update(eval_return=progress.last_eval_return, eval_return_std=float(np.std(episodes.returns)))
        if episodes.success is not None:
            row["eval_success"] = float(np.mean(episodes.success))
        log_row(row)

    def checkpoint() -> None:
        save_checkpoint(
            checkpoints,
            progress,
            config=config_yaml,
            loss=loss,
            optimizers=optimizers,
            replay=replay if cfg.checkpoint.save_replay else None,
            policy=policy_payload(spec, networks.actor, train_env.action_spec_unbatched, policy_metadata(cfg)),
        )

    def train(frames: int) -> None:
        collector = make_collector(
            train_env,
            networks.actor,
            total_frames=frames,
            frames_per_batch=cfg.collector.frames_per_batch,
            init_random_frames=max(0, cfg.collector.init_random_frames - progress.frames),
            policy_device=device,
        )
        updates_per_batch = cfg.collector.frames_per_batch * cfg.optim.utd_ratio
        bar = tqdm(
            total=cfg.collector.total_frames, initial=progress.frames, desc=cfg.run_name, unit="frame", mininterval=2.0
        )
        estimate = RunTimeEstimate(cfg.collector.total_frames, cfg.time_estimate_updates)
        for batch in collector:
            batch = progress.label_trajectories(batch)
            replay.extend(batch)
            progress.record_episodes(batch)
            if len(replay) >= cfg.collector.init_random_frames:
                for _ in range(updates_per_batch):
                    progress.add_stats(update())

            finished = progress.frames >= cfg.collector.total_frames
            if finished or progress.frames % cfg.eval.interval_frames == 0:
                run_evaluation()
            elif progress.frames % cfg.logger.interval_frames == 0:
                log_row(progress.pop_row())
            if finished or progress.frames % cfg.checkpoint.interval_frames == 0:
                checkpoint()
            bar.update(batch.numel())
            if message := estimate.observe(progress.frames, progress.updates):
                bar.write(message)
            bar.set_postfix(updates=progress.updates, eval_return=progress.last_eval_return, refresh=False)
        bar.close()
        collector.shutdown()

    remaining = cfg.collector.total_frames - progress.frames
    if remaining > 0:
        train(remaining)

    save_policy(run_dir / "policy.pt", spec, networks.actor, train_env.action_spec_unbatched, policy_metadata(cfg))
    plot_learning_curve(
        run_dir / "metrics.csv",
        run_dir / "learning_curve.png",
        title=cfg.run_name,
        target_bound=None if cfg.algo.preset in UNREGULARISED_PRESETS else cfg.algo.target_bound,
    )
    run.lock.release()
    print(f"run folder: {run_dir}")


if __name__ == "__main__":
    with config_errors():
        check_group_choices(sys.argv[1:])
    main()

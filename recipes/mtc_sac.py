"""Train MTC-SAC (You et al., ICML 2025) or an ablation on one task.

    python recipes/mtc_sac.py env=dmc/finger_spin                  # the paper's settings
    python recipes/mtc_sac.py env=dmc/walker_walk algo=sac network=small
    python recipes/mtc_sac.py resume=runs/<run folder>              # continue a stopped run

The run folder holds config.yaml, metrics.csv, learning_curve.png, checkpoints/ and policy.pt.
"""

from __future__ import annotations

import sys

import hydra
import numpy as np
import torch
from mtc_sac_utils import (
    METRIC_COLUMNS,
    check_group_choices,
    label_trajectories,
    loss_stats,
    make_loss_module,
    make_networks,
    make_replay,
    make_task_env,
    optimizer_groups,
    prepare_run,
    record_episodes,
    resolve_device,
    restore_checkpoint,
    save_checkpoint,
    save_final_policy,
    seed_everything,
)
from omegaconf import DictConfig
from torchrl.objectives import SoftUpdate
from torchrl.record.loggers import get_logger
from tqdm import tqdm

from torchrl_mtc.training import (
    CheckpointManager,
    MetricsCSV,
    evaluate,
    make_collector,
    make_optimizers,
    plot_learning_curve,
)


@hydra.main(config_path="../configs", config_name="config", version_base="1.3")
def main(cfg: DictConfig) -> None:
    cfg, run_dir = prepare_run(cfg)
    device = resolve_device(cfg.device)
    if cfg.threads:
        torch.set_num_threads(cfg.threads)
    seed_everything(cfg.seed)

    train_env = make_task_env(cfg, cfg.seed, train=True)
    eval_env = make_task_env(cfg, cfg.seed + 10_000, train=False, device=device)
    networks = make_networks(cfg, train_env, device)
    loss = make_loss_module(cfg, networks, train_env)
    loss_keys = [key for key in loss.out_keys if key.startswith("loss_")]
    optimizers = make_optimizers(optimizer_groups(loss, networks, cfg), cfg.optim.lr, cfg.algo.get("alpha_lr"))
    target_update = SoftUpdate(loss, tau=cfg.optim.tau)
    replay = make_replay(cfg, device)
    checkpoints = CheckpointManager(run_dir / "checkpoints", cfg.checkpoint.keep_last)
    metrics = MetricsCSV(run_dir / "metrics.csv", METRIC_COLUMNS)
    logger = None
    if cfg.logger.backend != "csv":
        extra = {"project": cfg.logger.project} if cfg.logger.backend == "wandb" else {}
        logger = get_logger(cfg.logger.backend, logger_name=str(run_dir), experiment_name=cfg.run_name, **extra)
    progress = restore_checkpoint(checkpoints, cfg, loss, optimizers, replay, metrics)
    train_env.set_seed(cfg.seed + progress.frames)  # a resumed run continues on fresh episodes
    compute_loss = torch.compile(loss) if cfg.compile else loss

    def update() -> dict[str, float]:
        out = compute_loss(replay.sample())
        for optimizer in optimizers.values():
            optimizer.zero_grad(set_to_none=True)
        sum(out[key] for key in loss_keys).backward()
        for optimizer in optimizers.values():
            optimizer.step()
        progress.updates += 1
        if progress.updates % cfg.optim.target_update_interval == 0:
            target_update.step()
        return loss_stats(loss, out)

    def log_row(row: dict) -> None:
        metrics.append(row)
        if logger is not None:
            for key, value in row.items():
                logger.log_scalar(key, value, step=progress.frames)

    def run_evaluation() -> None:
        result = evaluate(eval_env, networks.actor, cfg.eval.episodes, cfg.env.episode_length)
        progress.last_eval_return = float(np.mean(result["returns"]))
        row = progress.pop_row()
        row.update(eval_return=progress.last_eval_return, eval_return_std=float(np.std(result["returns"])))
        if "success" in result:
            row["eval_success"] = float(np.mean(result["success"]))
        log_row(row)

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
        last_traj_id = progress.traj_offset - 1
        bar = tqdm(
            total=cfg.collector.total_frames, initial=progress.frames, desc=cfg.run_name, unit="frame", mininterval=2.0
        )
        for batch in collector:
            batch = label_trajectories(batch, progress)
            last_traj_id = max(last_traj_id, int(batch["collector", "traj_ids"].max()))
            replay.extend(batch)
            record_episodes(batch, progress)
            progress.frames += batch.numel()
            if len(replay) >= cfg.collector.init_random_frames:
                for _ in range(updates_per_batch):
                    progress.add_stats(update())

            finished = progress.frames >= cfg.collector.total_frames
            if finished or progress.frames % cfg.eval.interval_frames == 0:
                run_evaluation()
            elif progress.frames % cfg.logger.interval_frames == 0:
                log_row(progress.pop_row())
            if finished or progress.frames % cfg.checkpoint.interval_frames == 0:
                save_checkpoint(checkpoints, cfg, progress, loss, optimizers, replay, last_traj_id)
            bar.update(batch.numel())
            bar.set_postfix(updates=progress.updates, eval_return=progress.last_eval_return, refresh=False)
        bar.close()
        collector.shutdown()

    remaining = cfg.collector.total_frames - progress.frames
    if remaining > 0:
        train(remaining)

    save_final_policy(run_dir, cfg, networks, train_env)
    plot_learning_curve(run_dir / "metrics.csv", run_dir / "learning_curve.png", title=cfg.run_name)
    print(f"run folder: {run_dir}")


if __name__ == "__main__":
    check_group_choices(sys.argv[1:])
    main()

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
from omegaconf import DictConfig
from run_config import check_group_choices, config_errors
from run_folder import prepare_run
from tqdm import tqdm
from training_run import TrainingRun

from torchrl_mtc.training import RunTimeEstimate


@hydra.main(config_path="../configs", config_name="config", version_base="1.3")
def main(cfg: DictConfig) -> None:
    with config_errors():  # a bad value, read or built, exits with its one-line message
        cfg, folder = prepare_run(cfg)
        run = TrainingRun(cfg, folder)
    progress, replay = run.progress, run.replay

    if progress.frames < cfg.collector.total_frames:
        collector = run.collector()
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
                    progress.add_stats(run.update())

            finished = progress.frames >= cfg.collector.total_frames
            if finished or progress.frames % cfg.eval.interval_frames == 0:
                run.evaluate()
            elif progress.frames % cfg.logger.interval_frames == 0:
                run.log(progress.pop_row())
            if finished or progress.frames % cfg.checkpoint.interval_frames == 0:
                run.checkpoint()
            bar.update(batch.numel())
            if message := estimate.observe(progress.frames, progress.updates):
                bar.write(message)
            bar.set_postfix(updates=progress.updates, eval_return=progress.last_eval_return, refresh=False)
        bar.close()
        collector.shutdown()

    run.finish()
    print(f"run folder: {folder.path}")


if __name__ == "__main__":
    with config_errors():
        check_group_choices(sys.argv[1:])
    main()

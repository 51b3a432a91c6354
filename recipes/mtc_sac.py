"""Train MTC-SAC (You et al., ICML 2025) or an ablation on one task.

    python recipes/mtc_sac.py env=dmc/finger_spin                  # the paper's settings
    python recipes/mtc_sac.py env=dmc/walker_walk algo=sac network=small
    python recipes/mtc_sac.py resume=runs/<run folder>              # continue a stopped run

The first line printed names the run folder, which holds config.yaml, provenance.yaml,
metrics.csv, mtc_sac.log (what the console showed, each resume appended), learning_curve.png,
checkpoints/ and policy.pt. Ctrl-C (or SIGTERM) stops at the end of the current batch with a
checkpoint and says how to resume; a second Ctrl-C exits at once.
"""

from __future__ import annotations

import sys

import hydra
from omegaconf import DictConfig
from run_config import check_group_choices, config_errors
from run_folder import prepare_run
from run_log import log, run_errors, run_log
from stop_signals import StopRequest, unsignalled_children
from tqdm import tqdm
from training_run import TrainingRun

from torchrl_mtc.training import RunTimeEstimate


@hydra.main(config_path="../configs", config_name="config", version_base="1.3")
def main(cfg: DictConfig) -> None:
    stop = StopRequest()
    with config_errors():  # a bad value exits with its one-line message, before the run starts
        cfg, folder = prepare_run(cfg)
    with run_log(folder.path), run_errors():  # from here on, errors are logged too
        log.info(f"run folder: {folder.path}")
        with unsignalled_children():  # the env workers leave the signals to this process
            run = TrainingRun(cfg, folder)
        stop.on_second = lambda _: log.info(run.resume_line(interrupted_again=True))
        if not stop.requested and run.progress.frames < cfg.collector.total_frames:
            train(run, stop)
        if stop.requested and run.progress.frames < cfg.collector.total_frames:
            run.stop()
            log.info(run.resume_line())
            raise SystemExit(stop.exit_status)
        run.finish()
        log.info(f"run folder: {folder.path}")


def train(run: TrainingRun, stop: StopRequest) -> None:
    """Collects and updates until the frame budget is spent, or until a stop is requested."""
    cfg, progress, replay = run.cfg, run.progress, run.replay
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
            log.info(message)
        bar.set_postfix(updates=progress.updates, eval_return=progress.last_eval_return, refresh=False)
        if stop.requested:
            break
    bar.close()
    collector.shutdown()


if __name__ == "__main__":
    with config_errors():
        check_group_choices(sys.argv[1:])
    main()

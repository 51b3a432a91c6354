"""Train MTC-SAC (You et al., ICML 2025) or an ablation on one task.

    python recipes/mtc_sac.py env=dmc/finger_spin                  # the paper's settings
    python recipes/mtc_sac.py env=dmc/walker_walk algo=sac network=small
    python recipes/mtc_sac.py resume=runs/<run folder>              # continue a stopped run

The first line printed names the run folder, which holds config.yaml, provenance.yaml,
metrics.csv, mtc_sac.log (what the console showed, each resume appended), learning_curve.png,
checkpoints/ and policy.pt. Ctrl-C (or SIGTERM) stops at the end of the current batch with a
checkpoint and says how to resume; a second Ctrl-C exits at once.

The builders are in :mod:`torchrl_mtc.recipes.mtc_sac_utils`, the run folder's plumbing (lock,
config checks, provenance, checkpoints, metrics) in :func:`~torchrl_mtc.recipes.run_folder.prepare_run`
and :class:`~torchrl_mtc.recipes.run_folder.RunRecords`.
"""

from __future__ import annotations

import sys

import hydra
import torch
from omegaconf import DictConfig
from tqdm import tqdm

from torchrl_mtc.data import unread_policy_entries
from torchrl_mtc.envs import concatenated_observation_keys
from torchrl_mtc.objectives import loss_parameter_groups, preset
from torchrl_mtc.recipes.mtc_sac_utils import (
    evaluate,
    loss_autocast,
    make_loss_module,
    make_network_spec,
    make_replay,
    make_target_update,
    make_task_env,
    seed_everything,
)
from torchrl_mtc.recipes.run_config import (
    check_group_choices,
    config_errors,
    register_resolvers,
    resolve_device,
)
from torchrl_mtc.recipes.run_folder import RunRecords, prepare_run
from torchrl_mtc.recipes.run_log import log, run_errors, run_log
from torchrl_mtc.recipes.stop_signals import StopRequest, unsignalled_children
from torchrl_mtc.training import (
    RunTimeEstimate,
    UpdateStep,
    loss_stats,
    make_collector,
    make_optimizers,
)


@hydra.main(config_path="../configs", config_name="config", version_base="1.3")
def main(cfg: DictConfig) -> None:
    register_resolvers()  # again in a launcher's job (submitit), which runs main alone
    stop = StopRequest()
    with config_errors():  # a bad value exits with its one-line message, before the run starts
        cfg, folder = prepare_run(cfg)
    with run_log(folder.path), run_errors():  # from here on, errors are logged too
        log.info(f"run folder: {folder.path}")
        device = resolve_device(cfg.device)
        if cfg.threads:
            torch.set_num_threads(cfg.threads)
        seed_everything(cfg.seed)

        # envs: training (perturbed; its workers leave the signals to this process), evaluation (clean)
        with unsignalled_children():
            train_env = make_task_env(cfg, cfg.seed, train=True)
        eval_env = make_task_env(cfg, cfg.seed + 10_000, train=False, device=device)

        # networks, loss and target networks, optimizers
        spec = make_network_spec(cfg, train_env)
        networks = spec.build(train_env.action_spec_unbatched).to(device)
        loss = make_loss_module(cfg, networks, train_env)
        target_update = make_target_update(loss, cfg.optim.tau)
        optimizers = make_optimizers(
            loss_parameter_groups(loss), cfg.optim.lr, cfg.algo.get("alpha_lr"), capturable=cfg.cudagraphs
        )

        # replay: what the loss reads (not the actor's latents, Gaussian and log-prob)
        replay = make_replay(cfg, spec, device, unread_policy_entries(networks.actor, loss))

        # the run's records, restored from its last checkpoint: a resume continues on fresh episodes
        run = RunRecords(cfg, folder, loss=loss, optimizers=optimizers, replay=replay, spec=spec, actor=networks.actor,
                         action_spec=train_env.action_spec_unbatched,
                         observation_keys=concatenated_observation_keys(eval_env, spec.observation_key))
        progress = run.restore()
        train_env.set_seed(cfg.seed + progress.frames)
        stop.on_second = lambda _: log.info(run.resume_line(interrupted_again=True))

        total_frames = cfg.collector.total_frames
        if not stop.requested and progress.frames < total_frames:
            # collector of the frames still to train, random ones first while the replay fills
            collector = make_collector(
                train_env,
                networks.actor,
                total_frames=total_frames - progress.frames,
                frames_per_batch=cfg.collector.frames_per_batch,
                init_random_frames=max(0, cfg.collector.init_random_frames - progress.frames),
                policy_device=device,
            )
            update = UpdateStep(loss, optimizers, None, compile=cfg.compile, compile_mode=cfg.compile_mode,
                                cudagraphs=cfg.cudagraphs, autocast=loss_autocast(cfg))
            metric_names = preset(cfg.algo.preset).metric_names
            bar = tqdm(total=total_frames, initial=progress.frames, desc=cfg.run_name, unit="frame", mininterval=2.0)
            estimate = RunTimeEstimate(total_frames, cfg.time_estimate_updates)
            for batch in collector:
                batch = progress.label_trajectories(batch)
                replay.extend(batch)
                progress.record_episodes(batch)
                if len(replay) >= cfg.collector.init_random_frames:
                    for _ in range(cfg.collector.frames_per_batch * cfg.optim.utd_ratio):  # updates per batch
                        progress.add_stats(loss_stats(update(replay.sample()), metric_names))
                        progress.updates += 1
                        if progress.updates % cfg.optim.target_update_interval == 0:
                            target_update.step()

                finished = progress.frames >= total_frames
                if finished or progress.frames % cfg.eval.interval_frames == 0:
                    evaluation = evaluate(networks.actor, eval_env, cfg)
                    progress.last_eval_return = evaluation["eval_return"]
                    run.log(progress.pop_row() | evaluation)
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

        if stop.requested and progress.frames < total_frames:
            log.info(run.stop())
            raise SystemExit(stop.exit_status)
        run.finish()
        log.info(f"run folder: {folder.path}")


if __name__ == "__main__":
    register_resolvers()  # before Hydra composes the config: hydra.run.dir reads ${run_dir:...}
    with config_errors():
        check_group_choices(sys.argv[1:])
    main()

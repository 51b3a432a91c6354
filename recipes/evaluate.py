"""Robustness, compressibility and predictability of a trained policy (paper section 5).

    python recipes/evaluate.py run=runs/<run folder>                  # every sweep, 30 episodes
    python recipes/evaluate.py run=runs/<run folder>/policy.pt sweep=mass levels=[0.5,1.0,1.5]
    python recipes/evaluate.py run=runs/<run folder> sweep=obs_noise metrics=false out=/tmp/eval

Writes robustness.csv and robustness.png (robustness_<sweep>.csv/.png for a single sweep, so
that it never replaces the paper's four), and unless ``metrics=false`` compressibility.csv,
predictability.csv, trajectory.csv (the first measured trajectory) and trajectories.png, into the
run folder (or ``out=``); ``video=true`` adds episode.mp4, one deterministic episode of the clean
task.
"""

from __future__ import annotations

import functools
from pathlib import Path

import hydra
from evaluate_utils import (
    ROBUSTNESS_COLUMNS,
    check_observation,
    check_settings,
    load_run,
    make_env_fn,
    plot_sweeps,
    resolve_sweeps,
    robustness_stem,
    sweep_names,
    write_csv,
    write_trajectory_metrics,
)
from omegaconf import DictConfig
from run_config import config_errors
from tqdm import tqdm

from torchrl_mtc.evaluation import (
    collect_trajectories,
    make_batched_env,
    record_episode,
    robustness_sweep,
)


@hydra.main(config_path="../configs", config_name="evaluate", version_base="1.3")
def main(cfg: DictConfig) -> None:
    # everything read or built from the config: a bad value exits with its one-line message
    with config_errors():
        sweep_names(cfg.sweep)
        check_settings(cfg)
        run = load_run(cfg.run)
        sweeps = resolve_sweeps(cfg, run)
        out = Path(cfg.out) if cfg.out is not None else run.folder
        out.mkdir(parents=True, exist_ok=True)
        max_steps = cfg.max_steps or run.env.episode_length
        env_fn = make_env_fn(run, max_steps)
        probe = env_fn(run.perturbation)
        check_observation(run, probe)
        probe.close()
    labels = {"task": run.task, "method": run.method, "seed": run.seed}
    trajectories = cfg.trajectories if cfg.metrics else 0
    bar = tqdm(
        total=cfg.episodes * sum(len(sweep.levels) for sweep in sweeps) + trajectories,
        desc=f"{run.task} {run.method} seed {run.seed}",
        unit="episode",
    )

    rows = []
    for sweep in sweeps:
        bar.set_postfix(sweep=sweep.name)
        sweep_rows = robustness_sweep(
            run.actor,
            env_fn,
            sweep,
            episodes=cfg.episodes,
            max_steps=max_steps,
            workers=cfg.workers,
            parallel=cfg.parallel,
            seed=cfg.seed,
            base_perturbation=run.perturbation,
            observation_shape=run.networks.observation_shape,
            observation_key=run.networks.observation_key,
            on_episodes=bar.update,
        )
        rows.extend({**labels, **row} for row in sweep_rows)
    columns = ROBUSTNESS_COLUMNS + (("success",) if "success" in rows[0] else ())
    stem = robustness_stem(cfg.sweep)
    write_csv(out / f"{stem}.csv", rows, columns)
    plot_sweeps(rows, sweeps, out / f"{stem}.png", f"{run.task} {run.method} seed {run.seed}")

    if cfg.metrics:
        bar.set_postfix(sweep="trajectories")
        steps = min(cfg.trajectory_steps, max_steps)
        env = make_batched_env(
            functools.partial(env_fn, run.perturbation),
            min(cfg.workers or trajectories, trajectories),
            cfg.parallel,
        )
        env.set_seed(cfg.seed)
        states, actions = collect_trajectories(
            run.actor, env, trajectories, steps, observation_key=run.networks.observation_key
        )
        env.close()
        bar.update(trajectories)
        write_trajectory_metrics(out, labels, states, actions, cfg, plot_steps=min(steps, 250))
    if cfg.video:
        bar.set_postfix(sweep="video")
        env = env_fn(run.perturbation)
        env.set_seed(cfg.seed)
        record_episode(run.actor, env, out / "episode.mp4", max_steps, fps=cfg.video_fps)
        env.close()
    bar.close()
    print(f"evaluation written to {out}")


if __name__ == "__main__":
    main()

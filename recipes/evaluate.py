"""Robustness, compressibility and predictability of a trained policy (paper section 5).

    python recipes/evaluate.py run=runs/<run folder>                  # every sweep, 30 episodes
    python recipes/evaluate.py run=runs/<run folder>/policy.pt sweep=mass levels=[0.5,1.0,1.5]
    python recipes/evaluate.py run=runs/<run folder> sweep=obs_noise metrics=false out=/tmp/eval
    python recipes/evaluate.py policy=my_module:make_policy env=dmc/walker_stand out=/tmp/eval

A thin command line over :func:`torchrl_mtc.evaluation.evaluate_policy`, which writes
robustness.csv and robustness.png (robustness_<sweep>.csv/.png for a single sweep, so that it
never replaces the paper's four), and unless ``metrics=false`` compressibility.csv,
predictability.csv, trajectory.csv (the first measured trajectory) and trajectories.png, into the
run folder (or ``out=``); ``video=true`` adds episode.mp4, one deterministic episode of the clean
task. ``policy=`` evaluates a policy trained elsewhere (docs/evaluation.md, "Evaluating a policy
trained elsewhere").
"""

from __future__ import annotations

import sys
from pathlib import Path

import hydra
from omegaconf import DictConfig
from tqdm import tqdm

from torchrl_mtc.evaluation import evaluate_policy
from torchrl_mtc.recipes.evaluate_utils import (
    check_observation,
    check_settings,
    load_policy_to_evaluate,
    make_env_fn,
    resolve_sweeps,
    sweep_names,
)
from torchrl_mtc.recipes.run_config import check_group_choices, config_errors


@hydra.main(config_path="../configs", config_name="evaluate", version_base="1.3")
def main(cfg: DictConfig) -> None:
    # everything read or built from the config: a bad value exits with its one-line message
    with config_errors():
        sweep_names(cfg.sweep)
        check_settings(cfg)
        run = load_policy_to_evaluate(cfg)
        sweeps = resolve_sweeps(cfg, run)
        if cfg.out is None and run.folder is None:
            raise ValueError("out=null: policy= has no run folder to write into; give out=<folder>.")
        out = Path(cfg.out) if cfg.out is not None else run.folder
        max_steps = cfg.max_steps or run.env.episode_length
        env_fn = make_env_fn(run, max_steps, cfg.observation_keys)
        probe = env_fn(run.perturbation)
        check_observation(run, probe)
        probe.close()
    trajectories = cfg.trajectories if cfg.metrics else 0
    bar = tqdm(
        total=cfg.episodes * sum(len(sweep.levels) for sweep in sweeps) + trajectories,
        desc=f"{run.task} {run.method} seed {run.seed}",
        unit="episode",
    )
    evaluate_policy(
        run.actor,
        env_fn,
        out,
        sweeps,
        labels=run.labels,
        episodes=cfg.episodes,
        max_steps=max_steps,
        metrics=cfg.metrics,
        video=cfg.video,
        family=run.family,
        base_perturbation=run.perturbation,
        observation_key=run.observation_key,
        observation_shape=run.networks.observation_shape if run.networks is not None else None,
        observation_keys=run.observation_keys,
        workers=cfg.workers,
        parallel=cfg.parallel,
        seed=cfg.seed,
        trajectories=cfg.trajectories,
        trajectory_steps=cfg.trajectory_steps,
        horizons=cfg.horizons,
        predictor_epochs=cfg.predictor_epochs,
        video_fps=cfg.video_fps,
        on_episodes=bar.update,
    )
    bar.close()
    print(f"evaluation written to {out}")


if __name__ == "__main__":
    with config_errors():
        check_group_choices(sys.argv[1:])
    main()

# python recipes/evaluate.py run=<run folder or policy.pt> [sweep=all] [episodes=30] [key=value ...]
# python recipes/evaluate.py policy=<module:function> env=<family>/<task> out=<folder> [key=value ...]
defaults:
  # with policy=: the env to evaluate it in, one of configs/env, e.g. env=dmc/walker_stand
  - env: null
  - override hydra/job_logging: stdout
  - _self_

# a training run folder (config.yaml and policy.pt, or checkpoints/) or a policy file
run: null
# or a policy trained elsewhere: module:function, where function(env) returns the policy (a
# TensorDictModule reading the env's observation and writing "action") for one clean env of
# env= or env_fn=; the module is imported from the working directory
policy: null
# with policy=, instead of env=: module:function, where function(perturbation) returns the env
# with those Perturbation settings (a dict, {} for the clean env); needs max_steps=
env_fn: null
# the order in which a dmc env concatenates the task's entries, e.g. [height,orientations,velocity]
# (TorchRL's CatTensors sorts them); null: the order the policy file records, else dm_control's
observation_keys: null
# the first columns of every row; null: the run's (policy=: the env's name, the policy's module, 0)
labels:
  task: null
  method: null
  seed: null
# obs_noise | action_noise | mass | distractors | all (the paper's four), or one of the Real-World
# RL suite's: action_delay | obs_delay | obs_dropped | action_dropped | obs_stuck | action_stuck |
# action_repeated | mass_drift
sweep: all
# levels of a single sweep; null: the paper's (Meta-World: action noise up to 2.0)
levels: null
# deterministic episodes per level (paper: 30)
episodes: 30
# episode length; null: the run's env.episode_length
max_steps: null
# envs stepped together; null: one per episode
workers: null
# step the envs in subprocesses (ParallelEnv) instead of one process (SerialEnv)
parallel: false
# seed of the evaluation envs (the same for every level)
seed: 0
# compressibility.csv, predictability.csv, trajectory.csv and trajectories.png
metrics: true
# trajectories and steps per trajectory measured (paper: 30 of 1000 steps)
trajectories: 30
trajectory_steps: 1000
# action prediction horizons t (paper: 3, 5, 8, 10) and training epochs of each predictor
horizons: [3, 5, 8, 10]
predictor_epochs: 50
# episode.mp4: one deterministic episode of the clean task, rendered offscreen (MUJOCO_GL=egl)
video: false
# frames per second of the video
video_fps: 30
# output folder; null: the run folder (or the policy file's folder); policy= needs one
out: null

hydra:
  output_subdir: null
  run:
    dir: .
  sweep:
    dir: multirun/evaluate/${now:%Y%m%d-%H%M%S}
    subdir: ${hydra.job.num}
  job:
    chdir: false

env:
  episode_length: 1000
  batch_size: 256
  total_frames: 1000000
  replay_capacity: 1000000
  latent_dim: 30
  random_shift: 0
  options: {}
  mtc:
    history_length: 8
    bound_weight: 1.0e-06
    target_bound: -0.5
  name: walker_stand
  family: dmc
  domain: walker
  task: stand
network:
  latent_dim: 30
  encoder_hidden:
  - 256
  - 256
  actor_hidden:
  - 256
  - 256
  critic_hidden:
  - 256
  - 256
  predictor_lstm_hidden: 256
  predictor_mlp_hidden:
  - 256
  - 256
  pixel_trunk:
    feature_dim: 50
    num_conv_layers: 4
    num_filters: 32
optim:
  lr: 0.0001
  tau: 0.01
  target_update_interval: 2
  utd_ratio: 1
algo:
  name: mtc_fast_dual
  preset: mtc
  history_length: 8
  trained_positions: 8
  policy_history: 1
  bound_weight: 1.0e-06
  target_bound: -0.5
  alpha_init: 1.0e-06
  alpha_lr: 0.001
  fixed_alpha: false
  entropy_init: 0.1
  target_entropy: auto
  gamma: 0.99
  loss_function: l2
  fused_predictor_pass: true
  stored_action_bound: false
collector:
  total_frames: 100000
  init_random_frames: 5000
  frames_per_batch: 1
  num_envs: 1
  parallel_envs: true
replay:
  capacity: 100000
  scratch_dir: null
  prefetch: null
  pin_memory: false
eval:
  interval_frames: 10000
  episodes: 10
checkpoint:
  interval_frames: 5000
  keep_last: 3
  save_replay: true
logger:
  backend: csv
  interval_frames: 1000
  project: torchrl-mtc
perturbation:
  obs_noise_std: 0.0
  action_noise_std: 0.0
  mass_scale: null
  distractor_dim: 0
seed: 6
device: auto
precision: fp32
compile: false
compile_mode: null
cudagraphs: false
threads: 1
resume: null
run_name: walker_stand_mtc_fast_dual_seed6

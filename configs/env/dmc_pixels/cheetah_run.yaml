# DeepMind Control cheetah/run from pixels (paper, appendix "Image-based DMC Tasks" and its table).
# Frames count agent steps: with action repeat 4, 125000 frames are the paper's 500k environment steps.
name: cheetah_run_pixels
family: dmc_pixels
domain: cheetah
task: run
# agent steps per episode: 1000 environment steps / action repeat
episode_length: 250
target_bound: -0.1
batch_size: 256
history_length: 5
bound_weight: 1.0e-4
latent_dim: 50
replay_capacity: 100000
total_frames: 125000
pixels:
  frame_stack: 3
  # the PlaNet benchmark's action repeat
  action_repeat: 4
  image_size: 84
  feature_dim: 50
  num_conv_layers: 4
  num_filters: 32
  random_shift: 4

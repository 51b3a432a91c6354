# DeepMind Control cartpole/swingup from pixels (paper, appendix "Image-based DMC Tasks" and its table).
# Frames count agent steps: with action repeat 8, 62500 frames are the paper's 500k environment steps.
name: cartpole_swingup_pixels
family: dmc_pixels
domain: cartpole
task: swingup
# agent steps per episode: 1000 environment steps / action repeat
episode_length: 125
target_bound: -0.1
batch_size: 256
history_length: 5
bound_weight: 1.0e-4
latent_dim: 50
replay_capacity: 100000
total_frames: 62500
pixels:
  frame_stack: 3
  # the PlaNet benchmark's action repeat
  action_repeat: 8
  image_size: 84
  feature_dim: 50
  num_conv_layers: 4
  num_filters: 32
  random_shift: 4

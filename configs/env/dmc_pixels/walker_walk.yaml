# DeepMind Control walker/walk from pixels (paper, appendix "Image-based DMC Tasks" and its table).
# Frames count agent steps: with action repeat 2, 250000 frames are the paper's 500k environment steps.
name: walker_walk_pixels
family: dmc_pixels
domain: walker
task: walk
# agent steps per episode: 1000 environment steps / action repeat
episode_length: 500
target_bound: -0.1
batch_size: 256
history_length: 5
bound_weight: 1.0e-4
latent_dim: 50
replay_capacity: 100000
total_frames: 250000
pixels:
  frame_stack: 3
  # the PlaNet benchmark's action repeat
  action_repeat: 2
  image_size: 84
  feature_dim: 50
  num_conv_layers: 4
  num_filters: 32
  random_shift: 4

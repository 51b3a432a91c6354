# DeepMind Control finger/spin, states (paper, Table "Hyperparameters used in MTC")
name: finger_spin
family: dmc
domain: finger
task: spin
episode_length: 1000
target_bound: -7.0
batch_size: 256

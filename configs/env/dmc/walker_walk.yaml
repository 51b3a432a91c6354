# DeepMind Control walker/walk, states (paper, Table "Hyperparameters used in MTC")
name: walker_walk
family: dmc
domain: walker
task: walk
episode_length: 1000
target_bound: -7.0
batch_size: 256

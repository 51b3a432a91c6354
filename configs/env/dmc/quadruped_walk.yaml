# DeepMind Control quadruped/walk, states (paper, Table "Hyperparameters used in MTC")
name: quadruped_walk
family: dmc
domain: quadruped
task: walk
episode_length: 1000
target_bound: -7.0
batch_size: 256

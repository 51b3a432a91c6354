# DeepMind Control walker/stand, states (paper, Table "Hyperparameters used in MTC")
name: walker_stand
family: dmc
domain: walker
task: stand
episode_length: 1000
target_bound: -0.5
batch_size: 256

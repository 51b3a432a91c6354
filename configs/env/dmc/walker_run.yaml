# DeepMind Control walker/run, states (paper, Table "Hyperparameters used in MTC")
name: walker_run
family: dmc
domain: walker
task: run
episode_length: 1000
target_bound: -7.0
batch_size: 256

# DeepMind Control hopper/stand, states (paper, Table "Hyperparameters used in MTC")
name: hopper_stand
family: dmc
domain: hopper
task: stand
episode_length: 1000
target_bound: -0.5
batch_size: 512

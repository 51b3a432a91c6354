# DeepMind Control acrobot/swingup, states (paper, Table "Hyperparameters used in MTC")
name: acrobot_swingup
family: dmc
domain: acrobot
task: swingup
episode_length: 1000
target_bound: -7.0
batch_size: 512

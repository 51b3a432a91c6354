# DeepMind Control cheetah/run, states (paper, Table "Hyperparameters used in MTC")
name: cheetah_run
family: dmc
domain: cheetah
task: run
episode_length: 1000
target_bound: -0.5
batch_size: 256

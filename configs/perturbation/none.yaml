# training-time perturbations (torchrl_mtc.envs.apply_perturbations); none by default
obs_noise_std: 0.0
action_noise_std: 0.0
mass_scale: null
distractor_dim: 0

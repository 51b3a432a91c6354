# domain randomisation: every body mass scaled by a factor drawn from [0.5, 1.5] at each reset
obs_noise_std: 0.0
action_noise_std: 0.0
mass_scale: [0.5, 1.5]
distractor_dim: 0

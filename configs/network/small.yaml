# CPU-sized actor and critic (256 x 2); encoder and predictors as in the paper
# dz: 30 for states, 50 for pixels (set by the task)
latent_dim: ${oc.select:env.latent_dim,30}
encoder_hidden: [256, 256]
actor_hidden: [256, 256]
critic_hidden: [256, 256]
predictor_lstm_hidden: 256
predictor_mlp_hidden: [256, 256]

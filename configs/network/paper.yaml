# The paper's sizes: encoder 256-256-2*dz, dz = 30; SAC base 1024 x 2; predictors LSTM 256 + 256-256
# dz: 30 for states, 50 for pixels (set by the task)
latent_dim: ${oc.select:env.latent_dim,30}
encoder_hidden: [256, 256]
actor_hidden: [1024, 1024]
critic_hidden: [1024, 1024]
predictor_lstm_hidden: 256
predictor_mlp_hidden: [256, 256]

# The quick start's networks (make quickstart), not the paper's: 64 x 2 encoder, actor and critic,
# predictors LSTM 32 + 32-32, so that InvertedPendulum-v5 gets its 7000 updates in minutes on a
# CPU; the latent keeps the task's size
defaults:
  - paper
  - _self_

encoder_hidden: [64, 64]
actor_hidden: [64, 64]
critic_hidden: [64, 64]
predictor_lstm_hidden: 32
predictor_mlp_hidden: [32, 32]

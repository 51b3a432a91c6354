# RPC-Orig's sizes (google-research rpc/): encoder 256-256 -> latent 10, a linear policy on the
# latent, critic 256 x 2, residual predictor 256 x 2; algo=rpc_orig selects it
defaults:
  - paper
  - _self_

latent_dim: 10
encoder_hidden: [256, 256]
actor_hidden: []
critic_hidden: [256, 256]
predictor_mlp_hidden: [256, 256]

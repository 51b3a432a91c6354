# Ablation: SAC on MTC's actor (the stochastic encoder and the policy on its latent), without the
# total-correlation regulariser; TorchRL's SACLoss.
defaults:
  - sac
  - _self_

name: sac_encoder
preset: sac_encoder

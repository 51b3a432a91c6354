# SAC-AE (Yarats et al., 2019), pixels only: plain SAC networks on the shared SAC-AE trunk plus a
# deterministic autoencoder; our shared SAC settings (docs/pixel_baselines.md). The preset fixes
# history_length = 1.
defaults:
  - sac
  - _self_

name: sac_ae
preset: sac_ae
# moving-average rate of the target trunk (the target critic's encoder)
trunk_tau: 0.05
# L2 penalty on the trunk's features
latent_penalty: 1.0e-6
# L2 penalty on the decoder's parameters (SAC-AE's Adam weight_decay)
decoder_weight_decay: 1.0e-7

# CURL (Laskin et al., ICML 2020), pixels only: plain SAC networks on the shared SAC-AE trunk plus an
# InfoNCE loss between two random shifts of each observation, keys from the trunk's moving average;
# our shared SAC settings (docs/pixel_baselines.md). The preset fixes history_length = 1.
defaults:
  - sac
  - _self_

name: curl
preset: curl
# moving-average rate of the target trunk (the contrastive keys and the target critic's encoder)
trunk_tau: 0.05

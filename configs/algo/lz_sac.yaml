# LZ-SAC (Saanum et al., NeurIPS 2023): plain SAC networks, an LZ4 compression prior on the last
# 3..49 actions; our shared SAC settings, not the paper's (docs/baselines.md). The preset fixes
# history_length=50.
defaults:
  - sac
  - _self_

name: lz_sac
preset: lz_sac
min_chunk_length: 3
# actions quantised as floor(a * resolution) before compression
resolution: 100.0

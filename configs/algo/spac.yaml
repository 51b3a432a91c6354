# SPAC (Saanum et al., NeurIPS 2023): plain SAC networks, a causal-transformer prior on the last
# 5..19 actions; our shared SAC settings (docs/baselines.md). The preset fixes history_length=20.
defaults:
  - sac
  - _self_

name: spac
preset: spac
min_chunk_length: 5
prior_embedding_dim: 30
prior_num_heads: 5
prior_num_layers: 2
prior_hidden_dim: 256
prior_dropout: 0.1

# The quick start's optimiser (make quickstart), not the paper's: Adam lr 1e-3 and a target critic
# that follows at tau 0.05 every update, so that the value of balancing reaches InvertedPendulum-v5's
# critic within its few thousand updates (the paper's lr 1e-4, tau 0.01 every 2 updates need far more)
defaults:
  - default
  - _self_

lr: 1.0e-3
tau: 0.05
target_update_interval: 1

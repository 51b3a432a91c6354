# MTC with a 10x faster dual: Adam lr 1e-3 on log alpha instead of the paper's 1e-4. A documented
# departure from the paper for budgets far below its 1M steps: Adam moves log alpha by about its
# learning rate per update, so alpha_t <= alpha_init * exp(alpha_lr * t) and with the paper's 1e-4
# the total-correlation constraint cannot bind before ~1e5 updates (docs/results.md, "The dual").
# Its runs are their own method (name) in every table and figure.
defaults:
  - mtc
  - _self_

name: mtc_fast_dual
alpha_lr: 1.0e-3

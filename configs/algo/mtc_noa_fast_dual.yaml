# MTC-NoA (no action predictor, m = 0) with mtc_fast_dual's 10x faster dual (Adam lr 1e-3 on
# log alpha), so that the paper's ablation can be compared with mtc_fast_dual at a CPU budget.
# Its runs are their own method (name) in every table and figure.
defaults:
  - mtc_noa
  - _self_

name: mtc_noa_fast_dual
alpha_lr: 1.0e-3

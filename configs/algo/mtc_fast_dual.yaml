# MTC with a 10x faster dual: Adam lr 1e-3 on log alpha instead of the paper's 1e-4. A documented
# departure from the paper for budgets far below its 1M steps: while the bound is below I_p, Adam
# moves log alpha by about kappa times its learning rate per update, alpha_t ~ alpha_init *
# exp(kappa * alpha_lr * t), with kappa measured 0.98 to 1.4 and at most 3.2 for
# Adam's defaults; with the paper's 1e-4 the total-correlation constraint cannot bind before ~1e5
# updates (docs/results.md, "The dual").
# Its runs are their own method (name) in every table and figure.
defaults:
  - mtc
  - _self_

name: mtc_fast_dual
alpha_lr: 1.0e-3

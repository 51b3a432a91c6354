# Adam everywhere (paper): critic, actor, predictors, temperature
lr: 1.0e-4
# critic target: soft update with tau every target_update_interval updates
tau: 0.01
target_update_interval: 2
# gradient updates per environment frame
utd_ratio: 1

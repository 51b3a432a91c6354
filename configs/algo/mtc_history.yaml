# MTC-history (appendix "Ablations on History-based Policies", Finger Spin): MTC whose policy reads
# the last policy_history observations of its episode, zero-padded at its start: the encoder's
# latents of each, concatenated, pi(a_t | z_{t-H+1}, ..., z_t); the loss takes them from its replay
# slices. The critic reads the current observation. The appendix gives no history length: the
# policy sees the history the bound's predictors model, algo.history_length (the task's, 8 for the
# state tasks) (docs/baselines.md, "History-based policies").
defaults:
  - mtc
  - _self_

name: mtc_history
policy_history: ${.history_length}

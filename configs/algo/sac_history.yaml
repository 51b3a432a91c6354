# SAC-history (appendix "Ablations on History-based Policies", Finger Spin): plain SAC whose MLP
# actor reads the last policy_history observations of its episode, stacked and zero-padded at its
# start (TorchRL's CatFrames; the replay stores the stack). The critic reads the current
# observation. The appendix gives no history length: the history MTC's predictors model on the
# task, env.mtc.history_length (8 for the state tasks), as algo=mtc_history
# (docs/baselines.md, "History-based policies").
defaults:
  - sac
  - _self_

name: sac_history
policy_history: ${env.mtc.history_length}

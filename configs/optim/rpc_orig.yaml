# RPC-Orig's optimiser (google-research rpc/train_eval.py): Adam lr 3e-4 for the actor, critic,
# temperature and dual, tau 0.005 every update; algo=rpc_orig selects it
defaults:
  - default
  - _self_

lr: 3.0e-4
tau: 0.005
target_update_interval: 1

# RPC-Orig (Eysenbach et al., NeurIPS 2021), states only: the authors' TF-Agents RPC as RPCLoss on
# its own networks (docs/rpc.md). It brings RPC's network (network/rpc_orig.yaml: latent 10, linear
# policy) and the original's optimiser (optim/rpc_orig.yaml: Adam 3e-4 everywhere, tau 0.005 every
# update) in place of the defaults; `fixes` holds a copy of both, and the recipe refuses a run whose
# network or optim differs from it (network=paper, network.latent_dim=30, optim.lr=1e-4, ...), naming
# each key. The preset fixes history_length = 1.
defaults:
  - sac
  - /network@fixes.network: rpc_orig
  - /optim@fixes.optim: rpc_orig
  - _self_
  - override /network@_global_.network: rpc_orig
  - override /optim@_global_.optim: rpc_orig

name: rpc_orig
preset: rpc_orig
# SAC temperature: TF-Agents' initial_log_alpha = 0; target_entropy "auto" is -dim(A)/2 here
entropy_init: 1.0
# KL budget per step in nats (train_eval.py default; the README's HalfCheetah example uses 0.3)
kl_constraint: 1.0
lambda_init: 1.0e-6
min_lambda: 1.0e-6
max_lambda: 1.0e6
# TF-Agents' reward_scale_factor, applied to the whole regularised reward
reward_scale: 0.1

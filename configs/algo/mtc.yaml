# MTC (paper): SAC on the total-correlation regularised reward, state and action bounds: the SAC
# settings of sac.yaml and the regulariser's. Per-task values come from the task's `mtc` node
# (configs/env/); the MTC variants in this folder inherit this file, and the values their preset
# fixes win over the task's through the `preset` resolver.
defaults:
  - sac
  - _self_

name: mtc
preset: mtc
history_length: ${preset:history_length,${env.mtc.history_length}}
bound_weight: ${preset:bound_weight,${env.mtc.bound_weight}}
target_bound: ${env.mtc.target_bound}
alpha_init: 1.0e-6
alpha_lr: 1.0e-4
fused_predictor_pass: true
stored_action_bound: false

# MTC-NoA ablation: no action predictor (m = 0)
name: mtc_noa
preset: mtc_noa
# tasks may set their own (pixel tasks: 3 or 5)
history_length: ${oc.select:env.history_length,8}
bound_weight: 0.0
target_bound: ${env.target_bound}
alpha_init: 1.0e-6
alpha_lr: 1.0e-4
entropy_init: 0.1
target_entropy: auto
gamma: 0.99
loss_function: l2
fused_predictor_pass: true
stored_action_bound: false

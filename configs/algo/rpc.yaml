# RPC: one-step latent dynamics q(z_{t+1} | z_t, a_t), m = 0
name: rpc
preset: rpc
history_length: 1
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

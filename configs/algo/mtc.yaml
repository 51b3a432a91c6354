# MTC (paper): SAC on the total-correlation regularised reward, state and action bounds.
# Per-task values come from the task's `mtc` node (configs/env/); the variants in this folder
# inherit this file, and the values their preset fixes (torchrl_mtc.objectives.PRESETS) win over
# the task's through the `preset` resolver.
name: mtc
preset: mtc
history_length: ${preset:history_length,${env.mtc.history_length}}
# K: transitions each slice trains (slices of history_length + K - 1 steps; env.batch_size counts
# transitions, so a batch holds batch_size / K slices); 1 is the paper's estimator
trained_positions: ${preset:trained_positions,1}
# H_pi: observations the actor reads, the current one (1, the paper's policies) or the last H_pi of
# its episode, zero-padded at its start (the appendix's history ablations: algo=mtc_history,
# sac_history); MTC's policy reads the encoder's latents of them, at most history_length
policy_history: 1
bound_weight: ${preset:bound_weight,${env.mtc.bound_weight}}
target_bound: ${env.mtc.target_bound}
alpha_init: 1.0e-6
alpha_lr: 1.0e-4
# keep the loss's alpha at its initial value, untrained: for the MTC presets the total-correlation
# multiplier at alpha_init (which may then be 0); for the SAC-based ones (sac, sac_encoder, lz_sac,
# spac, curl, sac_ae) the temperature at entropy_init; rpc_orig learns its temperature and refuses it
fixed_alpha: false
entropy_init: 0.1
target_entropy: auto
gamma: 0.99
loss_function: l2
fused_predictor_pass: true
stored_action_bound: false

# SAC, the paper's baseline: the state SAC of its base code (SAC-AE / pytorch_sac), an MLP actor on
# the observation (pixels: on the critic-trained trunk), TorchRL's SACLoss. These are the SAC
# settings every algo shares; mtc.yaml adds the regulariser's, and the other SAC-based algos
# (sac_encoder, sac_history, lz_sac, spac, curl, sac_ae, rpc_orig) their own. The values an algo's
# preset fixes (torchrl_mtc.objectives.PRESETS) win through the `preset` resolver.
name: sac
preset: sac
history_length: ${preset:history_length,1}
# K: transitions each slice trains (slices of history_length + K - 1 steps; env.batch_size counts
# transitions, so a batch holds batch_size / K slices); 1 is the paper's estimator
trained_positions: ${preset:trained_positions,1}
# H_pi: observations the actor reads, the current one (1, the paper's policies) or the last H_pi of
# its episode, zero-padded at its start (the appendix's history ablations: algo=mtc_history,
# sac_history); MTC's policy reads the encoder's latents of them, at most history_length
policy_history: 1
# keep the loss's alpha at its initial value, untrained: for the MTC algos the total-correlation
# multiplier at alpha_init (which may then be 0); for the SAC-based ones the temperature at
# entropy_init; rpc_orig learns its temperature and refuses it
fixed_alpha: false
entropy_init: 0.1
target_entropy: auto
gamma: 0.99
loss_function: l2

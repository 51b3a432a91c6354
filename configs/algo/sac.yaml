# SAC baseline: TorchRL's SACLoss on the same actor (encoder + policy) and critic
name: sac
preset: sac
history_length: 1
entropy_init: 0.1
target_entropy: auto
gamma: 0.99
loss_function: l2

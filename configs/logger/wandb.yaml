# metrics.csv is always written; this adds TorchRL's wandb logger (install wandb first)
backend: wandb
# training statistics are written every interval_frames
interval_frames: 1000
project: torchrl-mtc

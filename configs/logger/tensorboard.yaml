# metrics.csv is always written; this adds TorchRL's tensorboard logger (install tensorboard first)
backend: tensorboard
# training statistics are written every interval_frames
interval_frames: 1000
project: torchrl-mtc

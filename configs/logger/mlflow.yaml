# metrics.csv is always written; this adds TorchRL's mlflow logger (install mlflow first)
backend: mlflow
# training statistics are written every interval_frames
interval_frames: 1000
project: torchrl-mtc

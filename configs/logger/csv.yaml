backend: csv
# training statistics are written every interval_frames
interval_frames: 1000
project: torchrl-mtc

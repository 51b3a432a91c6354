# deterministic evaluation episodes every interval_frames
interval_frames: 20_000
episodes: 10

interval_frames: 50_000
keep_last: 3
# dump the replay buffer with each checkpoint (only the latest dump is kept)
save_replay: true

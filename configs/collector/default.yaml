# 1M for states; pixel tasks set theirs
total_frames: ${oc.select:env.total_frames,1000000}
# uniform random actions before learning starts
init_random_frames: 5000
# environment steps between update phases; updates per phase = frames_per_batch * optim.utd_ratio
frames_per_batch: 1

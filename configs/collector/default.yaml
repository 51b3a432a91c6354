# the task's budget (1M for states, 500k environment steps for pixels)
total_frames: ${env.total_frames}
# uniform random actions before learning starts
init_random_frames: 5000
# environments stepped together (each episode is kept whole in the replay)
num_envs: 1
# frames (over all envs) between update phases; updates per phase = frames_per_batch * optim.utd_ratio.
# One step of every env by default: with num_envs=1 the paper's one update per environment step.
# Larger batches (a multiple of num_envs) cut the collector's per-call overhead
frames_per_batch: ${.num_envs}
# step them in subprocesses (ParallelEnv) rather than one after the other in this process (SerialEnv)
parallel_envs: true

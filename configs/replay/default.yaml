# 1e6 for states, 1e5 for pixels (set by the task)
capacity: ${oc.select:env.replay_capacity,1000000}
# a folder for memory-mapped storage on disk (null: RAM)
scratch_dir: null

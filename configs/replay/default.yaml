capacity: 1_000_000
# a folder for memory-mapped storage on disk (null: RAM)
scratch_dir: null

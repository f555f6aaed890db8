"""Training runs: the block loop around the fused trainer, its run directory, checkpoints, tracking,
the compile cache and the device mesh. See docs/architecture.md for what may import what."""

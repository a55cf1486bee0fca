"""filters: everything the robot computes. It reads only sensor messages and the robot's own
models, never the simulator's truth; it imports nothing from ``coopmcl_env``."""

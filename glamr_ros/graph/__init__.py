"""Graph infrastructure: launcher, node runner, lockstep, ROS environment,
parameters, signal handling."""

"""`cocarry sweep`: many in-process trials of the follower over a grid or a random search of its
settings and its leaders, with a table, the best trials and plots (`tools.sweep.cli`)."""

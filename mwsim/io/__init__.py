"""Input/output: H5MD trajectories and restart data."""

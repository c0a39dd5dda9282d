"""Planning under GP uncertainty: path safety (seed 2) and GP-PRM."""

"""Studies: library functions that run grids of jobs and return plain-data results."""

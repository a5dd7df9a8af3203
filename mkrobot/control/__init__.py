"""Control laws (regulator, original and singularity-robust) and reference trajectories."""

"""The master/slave simulator: trajectories, the master's ideal IMU, the slave's error model."""

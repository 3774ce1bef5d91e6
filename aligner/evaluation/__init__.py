"""Estimators run over cases: the paper's experiment, the Monte Carlo harness, observability of a maneuver, the QDR IMU-to-IMU calibration."""

"""The estimators: aligner.estimate's entry point and registry, the differential method and its backends, IMU-to-IMU regression, windowed least squares, the Kalman filter."""

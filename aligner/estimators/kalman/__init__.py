"""The Kalman-filter estimator (method "kalman", the reference), one module per concern: noise (the noise and prior measured from the record), model (F, G, H, their discretisation, the update), filter (the run over a record), method (the EstimateResult, segments, aligner.estimate's entry).

The design (docs/formulation.md section 4.4) in full is docs/methods/kalman.md: the 15 to
21-state error state (39 with the axis matrices and flexure: one model, optional blocks), its
discretisation per IMU step, the velocity / attitude / position measurements, the Joseph
update on a scaled state, the feedforward and feedback modes, relinearisation passes,
the initial covariance from the transfer, the noise measured from the record, and the
observability flags.

    res = aligner.estimate(master, slave, method="kalman", measurements="velocity+attitude")
    res = kalman_align(master, slave, KalmanSettings(...))        # the same, plain function

kalman_align and estimate_kalman live in aligner.estimators.kalman.method, the filter's run in
aligner.estimators.kalman.filter, KalmanSettings in aligner.core.settings. This package
re-exports nothing: import from the module that holds the name.
"""

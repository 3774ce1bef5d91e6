"""Wandering biases, for every method: the bias instability found in the record, the bias at the end of the record and its mean, each with a sigma that covers it.

Applied by aligner.estimate to every method's result (:func:`with_bias_history`):

- bias_instability: per axis, the random-walk density q of the bias (m/s^2/sqrt(s) for
  the accelerometers, rad/s/sqrt(s) for the gyros). Route "record": from the method's
  own cumulative estimate series and its sigma, cut into stretches whose own estimates
  are compared at octave window lengths (an Allan-variance fit of white noise plus a
  random walk, aligner.diagnostics.instability); 0 where the record shows none (below
  a likelihood-ratio test at about 1 %), and `bound` says what it cannot exclude. An
  axis that shows no walk of its own takes the density its triad shows when the three
  axes fitted with one shared q pass the same test (`from_triad`). Route
  "setting": the Kalman filter given rw_bias_acc_mps2_rts / rw_bias_gyro_radps_rts
  models the walk itself, and those densities are reported.
- bias_acc_mps2 / bias_gyro_radps: the biases at the END of the record (what a user
  applies from then on). The method's estimate is a weighted mean over the record; its
  sigma becomes sqrt(sigma^2 + q^2 V_end), V_end the variance per unit q^2 by which a
  random walk moves the end value away from that weighted mean (T/3 for uniform
  weights over a record of length T: derivation in aligner.diagnostics.instability),
  and q the density the record cannot exclude (`q_cover`: the triad's one-sided 84 %
  upper limit of its shared q, or the axis's own q where larger), not only the one it
  shows: a walk too small to be detected still moves the end value. On constant biases
  this widens the sigma by a factor of about 2 at any record length (measured:
  benchmarks/results/mc_wandering_biases.md).
- bias_*_mean_*: the mean over the record, sigma sqrt(sigma^2 + q_cover^2 V_mean) (V_mean: the
  difference between the method's weights and uniform ones; 0 for uniform weights).
  With the Kalman filter's random walk modelled, its estimate is the end value and the
  mean is taken equal to it, with sigma sqrt(sigma^2 + q^2 T / 3).

Not with the differential method's filter=lowpass or the windowed method's
window=sliding (their series are not cumulative estimates): bias_instability then says
why, and the result is the method's.

The end value and the mean are the method's estimate, unchanged; with constant biases
only their sigma grows (by the walk the record cannot exclude, q_cover).
"""
from __future__ import annotations

import math

import numpy as np

from ..core import columns as C
from ..diagnostics.instability import (
    block_estimates,
    history_variances,
    triad_fits,
)

_AXES = (("acc", C.RESULT_BIAS_ACC, C.RESULT_SIGMA_ACC, C.RESULT_BIAS_ACC_MEAN, C.RESULT_SIGMA_ACC_MEAN,
          "m/s^2/sqrt(s)", "rw_bias_acc_mps2_rts"),
         ("gyro", C.RESULT_BIAS_GYRO, C.RESULT_SIGMA_GYRO, C.RESULT_BIAS_GYRO_MEAN, C.RESULT_SIGMA_GYRO_MEAN,
          "rad/s/sqrt(s)", "rw_bias_gyro_radps_rts"))


def _given_density(settings: dict, key: str) -> np.ndarray | None:
    v = settings.get(key)
    if v is None:
        return None
    a = np.broadcast_to(np.asarray(v, dtype=float).reshape(-1), (3,)).astype(float)
    return a if np.any(a > 0) else None


def with_bias_history(res):
    """Fill res.bias_instability and res.bias_mean and widen the end values' sigma (in
    place; returns res). A result without a series with sigma is left as it is."""
    series = res.series
    if C.TIME not in series or len(series[C.TIME]) < 3:
        return res
    not_cumulative = (res.settings.get("filter") == "lowpass" and "the low-pass filter (filter=lowpass)") or \
        (res.settings.get("window") == "sliding" and "the sliding window (window=sliding)")
    if not_cumulative and not (res.method == "kalman"):
        res.bias_instability = {"route": None, "reason": f"not estimated: the series of {not_cumulative} is not "
                                "a cumulative estimate of the record"}
        return res
    t = np.asarray(series[C.TIME], dtype=float)
    length_s = float(t[-1] - t[0])
    report: dict = {"route": None, "record_s": length_s}
    mean: dict = {}
    routes = set()
    for kind, key, skey, mkey, smkey, unit, setting in _AXES:
        value = np.asarray(getattr(res, key), dtype=float).copy()
        sigma = np.asarray(getattr(res, skey), dtype=float).copy()
        given = _given_density(res.settings, setting) if res.method == "kalman" else None
        q = np.zeros(3)
        entry = {"unit": unit, "q": [0.0] * 3, "bound": [None] * 3, "q_ml": [None] * 3, "lr": [None] * 3}
        sig_end, sig_mean = sigma.copy(), sigma.copy()
        blocks: list = [None] * 3
        for i in range(3):
            name = C.SERIES_BIAS[(0 if kind == "acc" else 3) + i]
            sname = "sigma_" + name
            if given is not None:
                q[i] = given[i]
                sig_mean[i] = math.sqrt(sigma[i] ** 2 + q[i] ** 2 * length_s / 3.0)
                routes.add("setting")
                continue
            if name not in series or sname not in series:
                continue
            t_mid, dur, y, var = block_estimates(t, series[name], series[sname])
            if len(y) == 0:
                continue
            blocks[i] = (t_mid, dur, y, var)
        q_cover = q.copy()
        if given is None and any(b is not None for b in blocks):
            # each axis's own fit (random_walk_density) and the triad's, in one recursion
            fits, triad = triad_fits(blocks)
            for i, fit in enumerate(fits):
                if fit is None:
                    continue
                routes.add("record")
                q[i] = fit["q"]
                entry["bound"][i] = fit["q_bound"] if math.isfinite(fit["q_bound"]) else None
                entry["q_ml"][i] = fit["q_ml"]
                entry["lr"][i] = fit["lr"]
            # an axis that shows no walk of its own while its triad does (one density
            # shared by the three: aligner.diagnostics.instability.triad_random_walk_density)
            # takes the triad's: a walk just below one axis's test is then still covered
            entry["triad_lr"] = triad["lr"]
            entry["from_triad"] = [False] * 3
            if triad["significant"]:
                for i in range(3):
                    if q[i] == 0 and triad["q"][i] > 0:
                        q[i] = triad["q"][i]
                        entry["from_triad"][i] = True
            # the sigmas cover the triad's upper limit of q (COVER_CHI2), or the axis's own q
            # where larger: a walk the record cannot exclude, not only one it shows
            q_cover = np.maximum(q, np.asarray(triad["q_cover"], dtype=float))
            for i in range(3):
                if q_cover[i] > 0 and blocks[i] is not None:
                    v_end, v_mean = history_variances(blocks[i][0] - t[0], blocks[i][3])
                    sig_end[i] = math.sqrt(sigma[i] ** 2 + q_cover[i] ** 2 * v_end)
                    sig_mean[i] = math.sqrt(sigma[i] ** 2 + q_cover[i] ** 2 * v_mean)
                else:
                    q_cover[i] = 0.0
        entry["q"] = q.tolist()
        entry["q_cover"] = q_cover.tolist()     # the density the end value's and the mean's sigma include
        entry["sigma_method"] = sigma.tolist()      # the method's own sigma, of its weighted mean
        report[kind] = entry
        mean[mkey], mean[smkey] = value, sig_mean
        setattr(res, skey, sig_end)
    if not routes:
        return res
    report["route"] = "setting" if routes == {"setting"} else "record" if routes == {"record"} else "setting+record"
    report["meaning"] = ("q: random-walk density of the bias per axis (0: the record shows none); route record: an "
                         "Allan-variance fit (white noise + random walk) of the estimates of consecutive stretches "
                         "of the record, from the cumulative estimate series and its sigma (maximum likelihood of "
                         "white noise + random walk; lr: the likelihood ratio against none, reported above "
                         "5.41); from_triad: axes that show no walk of their own given the density the three axes of the sensor show together (one q shared by the triad, triad_lr its statistic, the same test); bound: the largest q the record cannot exclude (~97.5 %); q_cover: the density the sigmas of the end value and the mean include, the triad's one-sided 84 % upper limit of its shared q (profile likelihood ratio 1) or the axis's q where larger, so that a walk too small to show is covered; route setting: the Kalman filter's rw_bias_* settings (q_cover = q)")
    res.bias_instability = report
    res.bias_mean = mean
    res.check()
    return res


def method_sigmas(res) -> tuple[np.ndarray, np.ndarray]:
    """(acc m/s^2, gyro rad/s) sigmas of the method's own estimate, before the end value's
    sigma was widened by the walk the record shows (res.bias_instability's "sigma_method"
    where the analysis ran, else the result's sigmas): what aligner.online reports, which
    sees the record only up to now."""
    inst = res.bias_instability if isinstance(res.bias_instability, dict) else {}
    out = []
    for kind, skey in (("acc", "sigma_bias_acc_mps2"), ("gyro", "sigma_bias_gyro_radps")):
        entry = inst.get(kind)
        out.append(np.asarray(entry["sigma_method"] if isinstance(entry, dict) and "sigma_method" in entry
                              else getattr(res, skey), dtype=float))
    return out[0], out[1]

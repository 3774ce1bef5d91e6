"""QDR flights cut into pieces: do the pieces' bias estimates agree within the sigma the method reports?

    python3 -m benchmarks.real_qdr_pieces [--data DIR] [--pieces 2] [--pairs 4-1,2-1] [--flights N,...] [--workers 2]

Data: D. Hurwitz and I. Klein, "Quadrotor Dead Reckoning with Multiple Inertial Sensors",
arXiv:2310.13452, 2023 (CC BY 4.0); located by aligner.io.qdr.qdr_dir() unless --data.

Per flight and DOT pair (DOT1 the master IMU, the drone's navigation solution its nav):
aligner.estimate(method="imu") with misalignment and time offset estimated, at its
defaults otherwise, on the whole flight and on each of --pieces consecutive pieces of
equal length. For each pair of neighbouring pieces A, B and each axis, the relative
bias over the piece (the result's bias_*_mean, the mean over the piece) gives

    z = (m_A - m_B) / sqrt(s_A^2 + s_B^2 + q^2 * 2 L / 3)

with s the pieces' sigma of the mean, q the random-walk density the whole flight's
result reports (bias_instability, 0 where the flight shows none) and L the piece's
length: 2 L q^2 / 3 is the variance by which a random walk moves the mean of one piece
away from the mean of the next (the integral of the overlap L - |s - u| of the two
pieces' increments, over L^2). "before": the same difference over the method's own
sigma alone (sigma_method, what the result said without the instability).

Development flights (Horizontal 1-20, StraightLine 1-2) and held-out ones (Horizontal
21-27, StraightLine 3-4) apart; nothing here is tuned on either. Writes
benchmarks/results/real_qdr_pieces.md and the section between the real-qdr-pieces
markers of docs/real-data.md.
"""
from __future__ import annotations

import argparse
import math
import time
import warnings
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

import aligner
from aligner.core.data import ImuData, MasterData, NavSolution
from aligner.io import qdr
from aligner.records.plausibility import PlausibilityWarning

from .harness import DOCS, RESULTS, command, machine_line, made_at, splice

BEGIN = "<!-- real-qdr-pieces: written by benchmarks/real_qdr_pieces.py; do not edit by hand -->"
END = "<!-- /real-qdr-pieces -->"
KINDS = (("gyro", "bias_gyro_mean_radps", "sigma_bias_gyro_mean_radps"),
         ("acc", "bias_acc_mean_mps2", "sigma_bias_acc_mean_mps2"))


def _nav_between(nav: NavSolution, t0: float, t1: float) -> NavSolution:
    m = (nav.t_s >= t0) & (nav.t_s <= t1)
    return NavSolution(nav.t_s[m], nav.rpy_rad[m], nav.v_ned_mps[m], nav.lat_rad[m], nav.lon_rad[m], nav.h_m[m])


def _imu_between(imu: ImuData, t0: float, t1: float) -> ImuData:
    return imu.subset((imu.t_s >= t0) & (imu.t_s <= t1))


def fit(flight, k: int, t0: float, t1: float) -> dict:
    """The imu method's result for DOT k against DOT1 over [t0, t1] (s): the means, their sigma,
    the method's own sigma and the random-walk densities, per kind (gyro, acc) as (3,) arrays."""
    nav = _nav_between(flight.nav, t0, t1)
    # the master's nav must cover the slave's epochs: the IMUs cut to the nav's span
    a, b = float(nav.t_s[0]), float(nav.t_s[-1])
    r = aligner.estimate(MasterData(nav=nav, imu=_imu_between(flight.imus[1], a, b)),
                         _imu_between(flight.imus[k], a, b), method="imu",
                         estimate_misalignment=True, estimate_time_offset=True)
    out: dict = {"length_s": b - a}
    bi = r.bias_instability or {}
    for kind, mkey, skey in KINDS:
        out[kind] = dict(mean=np.asarray(r.bias_mean[mkey], dtype=float),
                         sigma=np.asarray(r.bias_mean[skey], dtype=float),
                         sigma_method=np.asarray(bi.get(kind, {}).get("sigma_method", [math.nan] * 3), dtype=float),
                         q=np.asarray(bi.get(kind, {}).get("q", [0.0] * 3), dtype=float))
    return out


def flight_case(flight, k: int, pieces: int) -> dict:
    """z of neighbouring pieces (after / before), per kind: (pieces - 1, 3) arrays."""
    t_a, t_b = float(flight.nav.t_s[0]), float(flight.nav.t_s[-1])
    whole = fit(flight, k, t_a, t_b)
    edges = np.linspace(t_a, t_b, pieces + 1)
    parts = [fit(flight, k, edges[i], edges[i + 1]) for i in range(pieces)]
    rec: dict = {"length_s": t_b - t_a}
    for kind, _, _ in KINDS:
        q = whole[kind]["q"]
        z, zb = [], []
        for pa, pb in zip(parts[:-1], parts[1:]):
            d = pa[kind]["mean"] - pb[kind]["mean"]
            length = 0.5 * (pa["length_s"] + pb["length_s"])
            z.append(d / np.sqrt(pa[kind]["sigma"] ** 2 + pb[kind]["sigma"] ** 2 + q ** 2 * 2.0 * length / 3.0))
            zb.append(d / np.sqrt(pa[kind]["sigma_method"] ** 2 + pb[kind]["sigma_method"] ** 2))
        rec[kind] = dict(z=np.asarray(z), z_before=np.asarray(zb), walk_axes=int(np.sum(q > 0)))
    return rec


def _rms(x) -> float:
    x = np.asarray(x, dtype=float).ravel()
    x = x[np.isfinite(x)]
    return float(np.sqrt(np.mean(x ** 2))) if x.size else math.nan


def _short(name: str) -> str:
    group, path = name.split("/")
    return ("H" if group == "Horizontal" else "SL") + path.split("_")[1]


def tables(rows: list[dict], pieces: int) -> list[str]:
    out: list[str] = []
    for part, names in (("development", qdr.DEVELOPMENT), ("held out", qdr.HELD_OUT)):
        sel = [r for r in rows if r["flight"] in names]
        if not sel:
            continue
        out += [f"### {part.capitalize()} flights", "",
                "| flight | pair | s | gyro z (x, y, z) | gyro RMS z | before | walk axes | "
                "acc z (x, y, z) | acc RMS z | before | walk axes |",
                "|---|---|---|---|---|---|---|---|---|---|---|"]
        for r in sel:
            if "error" in r:
                out.append(f"| {_short(r['flight'])} | DOT{r['pair']} | | {r['error']} | | | | | | | |")
                continue
            cells = []
            for kind in ("gyro", "acc"):
                c = r[kind]
                zs = "; ".join(", ".join(f"{v:+.2f}" for v in row) for row in c["z"])
                cells += [zs, f"{_rms(c['z']):.2f}", f"{_rms(c['z_before']):.2f}", str(c["walk_axes"])]
            out.append(f"| {_short(r['flight'])} | DOT{r['pair'].replace('-', '-DOT')} | {r['length_s']:.0f} | "
                       + " | ".join(cells) + " |")
        ok = [r for r in sel if "error" not in r]
        summary = []
        for kind in ("gyro", "acc"):
            z = np.concatenate([r[kind]["z"].ravel() for r in ok]) if ok else np.zeros(0)
            zb = np.concatenate([r[kind]["z_before"].ravel() for r in ok]) if ok else np.zeros(0)
            summary.append(f"{kind} RMS z {_rms(z):.2f} (before {_rms(zb):.2f}; |z| > 3: "
                           f"{int(np.sum(np.abs(z) > 3))} of {z.size})")
        out += ["", f"All {part} flights ({len(ok)} flight-pairs, {pieces} pieces each): " + "; ".join(summary) + ".", ""]
    return out


def _case(args) -> dict:
    """One (flight, pair) case for main: its record, or the error that stopped it."""
    root, name, k, pieces = args
    # the plausibility checks' warnings (the drone's attitude against a DOT, the residual check)
    # are about the data, which the table shows; they would only bury the progress lines
    warnings.simplefilter("ignore", category=PlausibilityWarning)
    rec: dict = {"flight": name, "pair": f"{k}-1"}
    try:
        rec.update(flight_case(qdr.load_flight(Path(root) / name), k, pieces))
    except Exception as exc:  # a flight the method cannot fit is reported, not hidden
        rec["error"] = f"{type(exc).__name__}: {exc}"
    print(name, k, {kind: round(_rms(rec[kind]["z"]), 2) for kind in ("gyro", "acc") if kind in rec},
          rec.get("error", ""), flush=True)
    return rec


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", default=None, help="the QDR directory (default aligner.io.qdr.qdr_dir())")
    ap.add_argument("--pieces", type=int, default=2)
    ap.add_argument("--pairs", default="4-1,2-1", help="DOT pairs slave-master (master 1)")
    ap.add_argument("--flights", default=None, help="comma-separated flight names (default: all)")
    ap.add_argument("--workers", type=int, default=1, help="processes (flights in parallel)")
    ap.add_argument("--out", default=str(RESULTS / "real_qdr_pieces.md"))
    ap.add_argument("--docs", default=str(DOCS / "real-data.md"), help="page whose section is re-made ('' for none)")
    a = ap.parse_args(argv)
    root = Path(a.data) if a.data else qdr.qdr_dir()
    names = a.flights.split(",") if a.flights else qdr.flight_names(root)
    pairs = [int(p.split("-")[0]) for p in a.pairs.split(",")]
    t0 = time.time()
    cases = [(str(root), name, k, a.pieces) for name in names for k in pairs]
    if a.workers > 1:
        with ProcessPoolExecutor(a.workers) as pool:
            rows = list(pool.map(_case, cases))
    else:
        rows = [_case(c) for c in cases]
    cmd = command("real_qdr_pieces", *([f"--pieces {a.pieces}"] if a.pieces != 2 else []),
                  *([f"--pairs {a.pairs}"] if a.pairs != "4-1,2-1" else []),
                  *([f"--flights {a.flights}"] if a.flights else []))
    body = [
        "## Piece against piece: the imu method's bias sigma on real flights", "",
        f"Each flight is cut into {a.pieces} pieces of equal length and `aligner.estimate(method=\"imu\")` "
        "(DOT1 the master IMU, misalignment and time offset estimated) is run on each piece and on the "
        "whole flight. z: the difference of neighbouring pieces' mean relative bias (bias_*_mean) over "
        "sqrt(s_A² + s_B² + q² 2L/3), s the pieces' sigma of the mean, q the random-walk density the "
        "whole flight's result reports (0 where it shows none; walk axes: how many of the three have "
        "q > 0), L the piece's length; before: the same difference over the method's own sigma, "
        "without the instability. An RMS z near 1 says the sigma covers what moves the estimate within "
        "a flight; the data have no true biases, so this is all they can tell (a common error of both "
        "pieces, such as a scale factor the model lacks, does not show in a difference).", "",
        *tables(rows, a.pieces),
        made_at(cmd), "",
        f"Wall time {time.time() - t0:.0f} s. {machine_line()}", "",
        "Data: Hurwitz & Klein, arXiv:2310.13452 (CC BY 4.0)."]
    Path(a.out).write_text("# QDR flights piece against piece\n\n" + "\n".join(body) + "\n", encoding="utf-8")
    if a.docs:
        splice(a.docs, "\n".join([BEGIN, "", *body, "", END]), BEGIN, END)
    print(f"wrote {a.out}" + (f" and {a.docs}" if a.docs else ""))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

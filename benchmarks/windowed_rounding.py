"""The windowed method's numbers in one checkout against another's: the largest change in sigma units.

    python3 -m benchmarks.windowed_rounding --root OTHER_CHECKOUT [--duration 60] [--seeds 1]
        [--scenarios S1,S2,S3,S4] [--grades paper,navigation,tactical,industrial,consumer]

For a change that moves only rounding (the same model, its operations ordered
otherwise, e.g. the step's Jacobian by the chain rule over its stages instead of
CasADi's derivative of the whole step), this measures what moved. Each checkout runs in
its own child process (PYTHONPATH at its root; the C helpers are the editable
install's, aligner.csrc, the same for both: only Python and the CasADi JIT's generated
step differ) aligner.estimate(method="windowed") on simulated records (every scenario x
grade x seed, --duration s at 100 Hz) in three settings: the noise estimated (the
default), the grade's noise given, and the misalignment estimated too (noise
estimated). Printed per setting: the largest |change| of a bias estimate over its sigma,
of a sigma relative to itself, and of a series value (the growing window's) over its
sigma, over every record and axis, with the record where it is largest.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
SETTINGS = {"noise estimated": {}, "grade given": {"grade": None},
            "misalignment": {"estimate_misalignment": True}}


def _child(out: str, cases: list, duration: float) -> None:
    import warnings

    import numpy as np

    import aligner
    from aligner.core import columns as C

    res = {}
    for scenario, grade, seed in cases:
        sim = aligner.simulate(scenario, grade=grade, seed=seed, duration_s=duration,
                               misalignment_rad=[1e-3, -2e-3, 1.5e-3])
        for name, kw in SETTINGS.items():
            kw = {k: (grade if k == "grade" else v) for k, v in kw.items()}
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                try:
                    r = aligner.estimate(sim.master, sim.slave, method="windowed", **kw)
                except Exception as exc:           # the same failure in both checkouts is no change
                    res[f"{scenario}/{grade}/{seed}/{name}"] = dict(error=type(exc).__name__)
                    continue
            ser = r.series
            res[f"{scenario}/{grade}/{seed}/{name}"] = dict(
                x=np.r_[r.bias_acc_mps2, r.bias_gyro_radps].tolist(),
                sigma=np.r_[r.sigma_bias_acc_mps2, r.sigma_bias_gyro_radps].tolist(),
                series=np.array([ser[n] for n in C.SERIES_BIAS]).tolist(),
                series_sigma=np.array([ser["sigma_" + n] for n in C.SERIES_BIAS]).tolist())
    with open(out, "w") as fh:
        json.dump(res, fh)


def _run(root: Path, cases: list, duration: float) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        out = os.path.join(tmp, "out.json")
        # this file run as a script (the other checkout need not have it), that checkout's aligner
        env = dict(os.environ, PYTHONPATH=str(root))
        subprocess.run([sys.executable, __file__, "--child", out, json.dumps(cases), str(duration)],
                       check=True, env=env, cwd=tmp)
        with open(out) as fh:
            return json.load(fh)


def main(argv=None) -> int:
    import numpy as np

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--root", required=True, help="the other checkout (e.g. main's, from git archive)")
    ap.add_argument("--duration", type=float, default=60.0)
    ap.add_argument("--seeds", type=int, default=1)
    ap.add_argument("--scenarios", default="S1,S2,S3,S4")
    ap.add_argument("--grades", default="paper,navigation,tactical,industrial,consumer")
    args = ap.parse_args(argv)
    cases = [(s, g, seed) for s in args.scenarios.split(",") for g in args.grades.split(",")
             for seed in range(1, args.seeds + 1)]
    other = Path(args.root).resolve()
    a, b = _run(other, cases, args.duration), _run(ROOT, cases, args.duration)
    print(f"{len(cases)} records ({args.duration:g} s, 100 Hz); this checkout {ROOT} against {other}")
    for name in SETTINGS:
        worst = dict(x=(0.0, ""), sigma=(0.0, ""), series=(0.0, ""))
        failed = 0
        for key in a:
            if not key.endswith("/" + name):
                continue
            ra, rb = a[key], b[key]
            if "error" in ra or "error" in rb:
                failed += 1
                assert ra.get("error") == rb.get("error"), f"{key}: {ra} against {rb}"
                continue
            sig = np.asarray(ra["sigma"], dtype=float)
            ok = np.isfinite(sig) & (sig > 0)
            dx = np.abs(np.asarray(rb["x"]) - np.asarray(ra["x"]))[ok] / sig[ok]
            ds = np.abs(np.asarray(rb["sigma"]) / sig - 1)[ok]
            ssig = np.asarray(ra["series_sigma"], dtype=float)
            sok = np.isfinite(ssig) & (ssig > 0)
            dser = (np.abs(np.asarray(rb["series"]) - np.asarray(ra["series"]))[sok] / ssig[sok]) if sok.any() \
                else np.zeros(1)
            for k, v in (("x", dx), ("sigma", ds), ("series", dser)):
                m = float(np.max(v)) if v.size else 0.0
                if m >= worst[k][0]:
                    worst[k] = (m, key.rsplit("/", 1)[0])
        print(f"{name}: estimate {worst['x'][0]:.2e} sigma ({worst['x'][1]}), sigma {worst['sigma'][0]:.2e} "
              f"relative ({worst['sigma'][1]}), series {worst['series'][0]:.2e} sigma ({worst['series'][1]})"
              + (f"; {failed} records failed alike in both" if failed else ""))
    return 0


if __name__ == "__main__":
    if sys.argv[1:2] == ["--child"]:
        _child(sys.argv[2], [tuple(c) for c in json.loads(sys.argv[3])], float(sys.argv[4]))
        sys.exit(0)
    sys.exit(main())

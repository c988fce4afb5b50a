"""Speed of the identification toolkit (issue 3): prints figures, asserts nothing.

    PYTHONPATH=backend python bench/sysid_speed.py [--repeat 50]

* H and C on 1024 samples (target < 5 ms), against the same estimate written out
  from eq. 19-23 with numpy (:func:`grindforce.sysid.thesis_spectra`), run in this process.
* The full compliance fit of one eq. 24 record (branches, combined with
  hysteresis, intervals; target < 50 ms), against a single plain curve_fit of
  eq. 25 to the same pairs (numerical Jacobian) in this process.
* For information: a whole simulated FRF study (random input + table 2's sines).
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np
from scipy import optimize

from grindforce.sysid import (
    ComplianceStudySpec,
    ExperimentSpec,
    FrfStudySpec,
    fit_compliance,
    frequency_response,
    run_experiment,
    run_frf_study,
    thesis_spectra,
)


def _time(fn, repeat: int) -> float:
    """Median wall time of ``fn()``, s (after one warm-up call)."""
    fn()
    runs = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        runs.append(time.perf_counter() - t0)
    return statistics.median(runs)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeat", type=int, default=50)
    args = ap.parse_args(argv)

    rec = run_experiment(ExperimentSpec(units="thesis", output="position", measurement_noise=2.0))
    u, z = rec.u, rec.z

    def hand_written():
        puu, pzz, puz = thesis_spectra(u, z)
        return puz / puu, np.abs(puz) ** 2 / (puu * pzz)

    t_hc = _time(lambda: frequency_response(u, z), args.repeat)
    t_ref = _time(hand_written, args.repeat)
    print(f"H and C, 1024 samples, L = 256:  {1e3 * t_hc:7.3f} ms  (target < 5 ms)")
    print(f"  eq. 19-23 written out (numpy):  {1e3 * t_ref:7.3f} ms  ratio scipy/hand = {t_hc / t_ref:.2f}")

    spec = ComplianceStudySpec(units="thesis", amplitudes=[200],
                               plant={"compliance": {"preset": "thesis-sec5"}, "noise_std": 5.0,
                                      "hysteresis": 0.05, "hysteresis_width": 1.0})
    comp = run_experiment(spec.experiments()[0])
    cu, cf = comp.u, comp.z
    t_fit = _time(lambda: fit_compliance(cu, cf, pair_delay=4, transition=3.0, spec_units="thesis"), args.repeat)
    n = cu.size - 4
    keep = cu[:n] >= 0
    zz, ff = cu[:n][keep], cf[4:][keep]

    def plain_fit():
        return optimize.curve_fit(lambda x, a, b: (b / a) * np.expm1(a * x), zz, ff, p0=(0.01, 0.1))

    t_plain = _time(plain_fit, args.repeat)
    print(f"compliance fit, 1020 pairs (2 branches + combined with hysteresis, CIs): {1e3 * t_fit:7.3f} ms"
          "  (target < 50 ms)")
    print(f"  one plain curve_fit of eq. 25:  {1e3 * t_plain:7.3f} ms  ratio full/plain = {t_fit / t_plain:.2f}")

    frf = FrfStudySpec(units="thesis", output="acceleration")
    t_study = _time(lambda: run_frf_study(frf), max(3, args.repeat // 10))
    print(f"whole simulated FRF study (random + 4 sines, simulation included): {1e3 * t_study:7.2f} ms")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

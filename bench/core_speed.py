"""Speed of the numerical core, printed beside a plain per-tick Python loop run in the same process.

Two figures (medians of repeats):

1. One 1024-tick pass of the thesis' nonlinear law (eq. 63-69, K 0.14) on the nominal
   plant (5-tick delay, contact-only exponential compliance a 0.011 /count, b 0.17 dN/count,
   0-200 dN at 0.14 Hz) through :func:`grindforce.control.simulate.simulate`: target <= 5 ms.
2. A batch sweep of the same pass over many gains through
   :func:`grindforce.control.simulate.simulate_batch`: target >= 1,000,000 ticks/s.

The baseline is the same law and plant written the way a first implementation would
be: one Python loop per tick over numpy scalars (np.exp, np.log, np.sum on a list).
The bench checks the baseline gives the same forces as the core before timing it.
Figures are printed, never asserted. Run: ``make bench`` (or ``python bench/core_speed.py``).
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "backend"))

from grindforce.control.simulate import simulate, simulate_batch  # noqa: E402
from grindforce.control.spec import RunSpec  # noqa: E402

TICKS = 1024


def nominal_spec(gain: float = 0.14) -> RunSpec:
    return RunSpec.model_validate({
        "units": "product",
        "delay": 5,
        "plant": {"compliance": {"preset": "thesis-a0.011-b0.17"}},
        "model": {"preset": "thesis-a0.011-b0.17"},
        "law": {"kind": "nonlinear", "gain": gain},
        "profile": {"kind": "sinusoid", "amplitude": 10.0, "offset": 0.0, "frequency": 0.13951, "ticks": TICKS},
    })


def naive_pass(r, a, b, gain, n, d):
    """The nonlinear law (eq. 63-69) on the delay + contact-only compliance, one tick at a time."""
    r = np.asarray(r, dtype=np.float64)
    r_ext = np.concatenate([r, np.full(n, r[-1])])
    ticks = r.size
    sent = np.zeros(ticks)
    y = np.zeros(ticks)

    def force(x):  # P(x, 0), eq. 67
        return np.sign(x) * (b / a) * (np.exp(a * np.abs(x)) - 1.0)

    def deflection(v):  # R(v, 0), eq. 68
        return np.sign(v) * np.log(1.0 + a * np.abs(v) / b) / a

    in_flight = [np.float64(0.0)] * (n - 1)
    u = np.float64(0.0)
    for k in range(ticks):
        position = sent[k - n] if k >= n else 0.0  # the command computed n ticks ago
        delta = position - d[k]
        y[k] = force(delta) if delta > 0 else 0.0  # the work cannot pull
        psi = force(deflection(y[k]) + np.sum(in_flight))  # eq. 51-53
        if k < n:
            v = r_ext[k + n - 1]  # open loop for the first n ticks (eq. 69)
        else:
            v = (1.0 - gain) * r_ext[k + n - 1] + gain * psi
        du = deflection(r_ext[k + n]) - deflection(v)
        if k == 0:
            du += deflection(r_ext[n - 1])  # phi, eq. 47
        in_flight = in_flight[1:] + [du]
        u = u + du
        sent[k] = u
    return y


def median_time(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--batch", type=int, default=1000, help="passes in the batch sweep (default 1000)")
    ap.add_argument("--repeats", type=int, default=15, help="repeats of the single pass (default 15)")
    ap.add_argument("--quick", action="store_true", help="few repeats and a small batch (for CI)")
    args = ap.parse_args(argv)
    if args.quick:
        args.batch, args.repeats = 100, 3

    spec = nominal_spec()
    prod = spec.to_product()
    model = prod.model.resolve("product")
    r = prod.reference()
    d = prod.disturbance_values()
    ref = simulate(spec)
    y_naive = naive_pass(r, model.a, model.b, 0.14, prod.delay, d)
    agreement = float(np.max(np.abs(y_naive - ref.y)))
    print(f"baseline agrees with the core: max |y_naive - y_core| = {agreement:.2e} N over {TICKS} ticks")

    t_core = median_time(lambda: simulate(spec), args.repeats)
    t_naive = median_time(lambda: naive_pass(r, model.a, model.b, 0.14, prod.delay, d), max(3, args.repeats // 3))
    print(f"one {TICKS}-tick pass, nonlinear law, nominal plant (median of {args.repeats}):")
    print(f"  core simulate():       {t_core * 1e3:8.3f} ms   (target <= 5 ms)")
    print(f"  plain per-tick loop:   {t_naive * 1e3:8.3f} ms")
    print(f"  speed-up:              {t_naive / t_core:8.1f} x")

    gains = np.linspace(0.0, 1.0, args.batch)
    specs = [nominal_spec(float(g)) for g in gains]
    batch_repeats = 3 if args.quick else 5
    t_batch = median_time(lambda: simulate_batch(specs), batch_repeats)
    some = specs[:: max(1, args.batch // 4)]
    rows = simulate_batch(some).y
    row_agreement = max(float(np.max(np.abs(rows[i] - simulate(s).y))) for i, s in enumerate(some))
    rate_core = args.batch * TICKS / t_batch
    naive_passes = 3 if args.quick else 10
    t_naive_sweep = median_time(
        lambda: [naive_pass(r, model.a, model.b, float(g), prod.delay, d) for g in gains[:naive_passes]], 3)
    rate_naive = naive_passes * TICKS / t_naive_sweep
    print(f"batch sweep over K, {args.batch} passes x {TICKS} ticks (median of {batch_repeats}):")
    print(f"  core simulate_batch(): {rate_core:12,.0f} ticks/s  ({t_batch * 1e3:.1f} ms; target >= 1,000,000)")
    print(f"  plain per-tick loop:   {rate_naive:12,.0f} ticks/s  ({naive_passes} passes, one after another)")
    print(f"  speed-up:              {rate_core / rate_naive:12.1f} x")
    print(f"  batch rows agree with simulate(): max difference {row_agreement:.2e} N")
    return 0


if __name__ == "__main__":
    sys.exit(main())

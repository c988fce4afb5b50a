"""Stability of P and PI behind an n-tick delay (section 6.4, eq. 31-33, figure 28)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.testing import assert_allclose
from scipy import signal

from grindforce.control import units
from grindforce.control.compliance import ExponentialCompliance
from grindforce.control.laws.linear import PI, Proportional
from grindforce.control.simulate import simulate
from grindforce.control.spec import RunSpec
from grindforce.control.stability import (
    linearised_loop_gain,
    linearised_pi,
    max_stable_gain_pi,
    max_stable_gain_proportional,
    pi_polynomial,
    pi_stability,
    pi_stability_curve,
    proportional_stability,
)

UNUSED_MODEL = ExponentialCompliance(1.0, 1.0)  # P and PI do not invert a model


# -- proportional control, eq. 31-32 -----------------------------------------------
@pytest.mark.parametrize("kp, stable", [(0.5, True), (0.99, True), (1.01, False), (2.0, False)])
def test_proportional_five_ticks_stable_iff_kp_below_one(kp, stable):
    res = proportional_stability(kp, 5)
    assert res.poles.shape == (5,)
    assert res.stable is stable


@settings(max_examples=60, deadline=None)
@given(n=st.integers(1, 12), kp=st.floats(1e-3, 3.0))
def test_proportional_poles_have_modulus_kp_to_the_one_over_n(n, kp):
    res = proportional_stability(kp, n)
    assert_allclose(np.abs(res.poles), kp ** (1.0 / n), rtol=1e-6)
    assert_allclose(res.poles**n, -kp, atol=1e-9 * max(1.0, kp))
    assert res.stable == (kp ** (1.0 / n) < 1.0)


@pytest.mark.parametrize("n", [1, 2, 5, 9])
def test_proportional_bound_is_one_for_every_delay(n):
    bound = max_stable_gain_proportional(n)
    assert_allclose(bound.max_loop_gain, 1.0, rtol=1e-9)
    assert_allclose(bound.crossing_frequency, np.pi / n, rtol=1e-6)  # the slowest pole pair


# -- PI control, eq. 33 ------------------------------------------------------------------
def test_pi_polynomial_is_eq33():
    # Ti (z^6 - z^5) + KP ((Ti + 1) z - Ti), n = 5, Ti = 20, KP = 0.5
    assert_allclose(pi_polynomial(0.5, 20, 5), [20, -20, 0, 0, 0, 0.5 * 21, -0.5 * 20])


def test_pi_bound_at_ti_20_is_the_thesis_097():
    bound = max_stable_gain_pi(20, 5)
    assert_allclose(bound.max_loop_gain, 0.97, atol=0.005)  # "For Ti = 20 ... KP < 0.97"
    assert pi_stability(0.999 * bound.max_loop_gain, 20, 5).stable
    assert not pi_stability(1.001 * bound.max_loop_gain, 20, 5).stable
    assert_allclose(pi_stability(bound.max_loop_gain, 20, 5).spectral_radius, 1.0, atol=1e-9)


def _gain_margin_from_frequency_response(ti: float, n: int) -> float:
    """Independent reference: 1/|L| where the open loop L = C z^-n crosses the negative real axis."""
    b = np.r_[np.zeros(n), ti + 1.0, -ti]  # z^-n ((Ti + 1) - Ti z^-1)
    a = np.array([ti, -ti])  # Ti (1 - z^-1)
    w, h = signal.freqz(b, a, worN=np.linspace(1e-4, np.pi, 400_001))
    cross = np.flatnonzero(np.sign(h.imag[:-1]) != np.sign(h.imag[1:]))
    if abs(h.imag[-1]) < 1e-9:  # L is real at w = pi: a crossing there (odd n) has no sign change
        cross = np.r_[cross, h.size - 1]
    cross = cross[h.real[cross] < 0]
    return float(np.min(-1.0 / h.real[cross]))


@pytest.mark.parametrize("ti, n", [(1.0, 5), (3.0, 5), (20.0, 5), (75.0, 5), (20.0, 1), (10.0, 3), (20.0, 8)])
def test_pi_bound_matches_the_gain_margin_of_scipy_frequency_response(ti, n):
    assert_allclose(max_stable_gain_pi(ti, n).max_loop_gain, _gain_margin_from_frequency_response(ti, n), rtol=1e-5)


@settings(max_examples=30, deadline=None)
@given(ti=st.floats(0.5, 200.0), n=st.integers(1, 10))
def test_pi_stable_below_the_bound_unstable_above(ti, n):
    kp = max_stable_gain_pi(ti, n).max_loop_gain
    assert 0 < kp < 1
    for frac in (0.05, 0.5, 0.99):
        assert pi_stability(frac * kp, ti, n).stable
    assert not pi_stability(1.01 * kp, ti, n).stable


def test_figure28_curve_rises_with_ti_toward_one():
    curve = pi_stability_curve(delay=5)
    kp = curve.max_loop_gain
    assert np.all(np.diff(curve.integral_time) > 0)
    assert np.all(np.diff(kp) > 0)
    assert kp[0] < 0.5 and kp[-1] > 0.99
    assert np.all(kp < 1.0)
    far = max_stable_gain_pi(1e4, 5).max_loop_gain  # PI tends to P (bound 1) as Ti grows
    assert_allclose(far, 1.0, atol=1e-3)
    d = curve.to_dict()
    assert d["delay"] == 5 and len(d["points"]) == kp.size


@pytest.mark.parametrize("bad", [dict(integral_time=0.0), dict(integral_time=float("nan")), dict(delay=0),
                                 dict(delay=2.5)])
def test_bad_arguments_name_the_field(bad):
    kw = dict(integral_time=20.0, delay=5) | bad
    field = next(iter(bad))
    with pytest.raises(ValueError, match=field):
        max_stable_gain_pi(**kw)


# -- the roots agree with a time simulation of the real controllers on a linear plant ------
def _linear_loop(controller, stiffness: float, n: int, ticks: int) -> np.ndarray:
    """y_(k+n) = P u_(k+n): a linear stiffness behind the n-tick delay, driven by a core law."""
    y = np.zeros(ticks)
    sent = []
    for k in range(ticks):
        y[k] = stiffness * sent[k - n] if k >= n else 0.0
        sent.append(controller.step(k, y[k]))
    return y


def _growth_per_tick(e: np.ndarray, window: int = 60) -> float:
    """Per-tick growth of the error envelope between two late windows."""
    k1, k2 = e.size // 2, e.size - window
    m1 = np.max(np.abs(e[k1:k1 + window]))
    m2 = np.max(np.abs(e[k2:]))
    return (m2 / m1) ** (1.0 / (k2 - k1))


@pytest.mark.parametrize("frac", [0.9, 1.1])
def test_pi_time_simulation_converges_below_and_diverges_above_the_bound(frac):
    n, ti, stiffness, ticks = 5, 20.0, 2.0, 1200
    kp = frac * max_stable_gain_pi(ti, n).max_loop_gain
    r = np.ones(ticks)
    y = _linear_loop(PI(r, n, UNUSED_MODEL, gain=kp / stiffness, integral_time=ti), stiffness, n, ticks)
    rho = pi_stability(kp, ti, n).spectral_radius
    growth = _growth_per_tick(y - r)
    assert_allclose(growth, rho, rtol=2e-3)
    assert (growth < 1) == (frac < 1)


@pytest.mark.parametrize("kp", [0.8, 1.2])
def test_proportional_time_simulation_decays_at_the_pole_modulus(kp):
    n, ticks = 5, 400
    r = np.ones(ticks)
    y = _linear_loop(Proportional(r, n, UNUSED_MODEL, gain=kp), 1.0, n, ticks)
    final = kp / (1 + kp)  # eq. 31's DC gain: P leaves a steady-state error
    growth = _growth_per_tick(y - final)
    assert_allclose(growth, kp ** (1 / n), rtol=1e-3)


# -- the exponential compliance, linearised (figure 30) ------------------------------------
def test_loop_gain_in_thesis_and_product_units_agree():
    thesis = ExponentialCompliance(0.011, 0.17)  # the thesis' numbers: 1/count, dN/count
    product = ExponentialCompliance.from_thesis(0.011, 0.17)
    f_dn = np.array([0.0, 100.0, 400.0])
    kp_thesis = linearised_loop_gain(0.3, thesis, f_dn)
    kp_product = linearised_loop_gain(units.gain_from_thesis(0.3), product, units.dn_to_n(f_dn))
    assert_allclose(kp_thesis, 0.3 * (0.011 * f_dn + 0.17))
    assert_allclose(kp_product, kp_thesis, rtol=1e-12)


def _pi_step(final_dn: float) -> np.ndarray:
    spec = RunSpec.model_validate({
        "units": "thesis", "delay": 5,
        "plant": {"compliance": {"a": 0.011, "b": 0.17}}, "model": {"a": 0.011, "b": 0.17},
        "law": {"kind": "pi", "gain": 0.3, "integral_time": 20},
        "profile": {"kind": "step", "initial": 0, "final": final_dn, "ticks": 1024},
    })
    return simulate(spec).y


def test_pi_crosses_the_bound_as_force_rises_figure30():
    lin = linearised_pi(0.3, 20, ExponentialCompliance(0.011, 0.17), [50, 150, 250, 300, 400])
    assert_allclose(lin.bound_force, (lin.bound.max_loop_gain / 0.3 - 0.17) / 0.011)
    assert 200 < lin.bound_force < 350  # dN: "high forces", within the thesis' 400 dN
    assert list(lin.stable) == [True, True, True, False, False]
    assert np.all(np.diff(lin.loop_gain) > 0)
    # The nonlinear plant behaves like its linearisation on either side of the bound:
    # a step to 10 % below it settles, 10 % above it the oscillation grows.
    below = _pi_step(0.9 * lin.bound_force)
    above = _pi_step(1.1 * lin.bound_force)
    late, later = slice(500, 700), slice(824, 1024)
    assert np.ptp(below[later]) < 0.1 * np.ptp(below[late]) + 1e-6
    assert np.ptp(above[later]) > 10 * np.ptp(above[late])

"""The qualitative results of sections 6.4 and 6.8, simulated through RunSpec + simulate.

Specs are in thesis units (counts, dN) so the numbers read like the thesis' figures.
Errors are y - r (the thesis' sign). Where linear analysis gives a number
(final values, the ramp error of a type-1 loop, eq. 33's bound) the test checks it.
"""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy.optimize import brentq

from grindforce.control import units
from grindforce.control.compliance import ExponentialCompliance
from grindforce.control.disturbances import CONTOUR_SPEED
from grindforce.control.simulate import simulate
from grindforce.control.spec import RunSpec

PI_FIG29 = {"kind": "pi", "gain": 0.3, "integral_time": 20}  # K 0.3 count/dN, Ti 20 ticks
NONLINEAR = {"kind": "nonlinear", "gain": 0.14}
THESIS = {"compliance": {"a": 0.011, "b": 0.17}}
SINE_100 = {"kind": "sinusoid", "amplitude": 50, "offset": 0, "frequency": 0.13951, "ticks": 1024}


def run(law, profile, plant=THESIS, model=None, disturbance=None):
    spec = {"units": "thesis", "delay": 5, "plant": plant, "law": law, "profile": profile,
            "model": model or {"a": 0.011, "b": 0.17}}
    if disturbance:
        spec["disturbance"] = disturbance
    return simulate(RunSpec.model_validate(spec))


def step(final, ticks=1024, step_time=3.584):
    return {"kind": "step", "initial": 0, "final": final, "step_time": step_time, "ticks": ticks}


def tail_swing(res, ticks=300):
    """Peak-to-peak of the measured force over the last ``ticks``: the size of a sustained oscillation."""
    return float(np.ptp(res.y[-ticks:]))


def roughness(res):
    """RMS of the tick-to-tick change of the error: high for a loop that rings at a few ticks' period."""
    return float(np.sqrt(np.mean(np.diff((res.y - res.r)[5:]) ** 2)))


# -- section 6.4: proportional ----------------------------------------------------------------
B_LINEAR = 0.17
NEAR_LINEAR = {"compliance": {"a": 1e-5, "b": B_LINEAR}, "contact": "bilateral"}
"""Stiffness 0.17 dN/count, varying by about 0.1 % over the forces reached: a linear spring."""


@pytest.mark.parametrize("kp", [0.5, 0.9])
def test_proportional_converges_below_kp_1(kp):
    """Eq. 31-32: stable for KP < 1, settling where y = P(K (r - y)) (about KP r / (1 + KP))."""
    r = 20.0
    res = run({"kind": "proportional", "gain": kp / B_LINEAR}, {"kind": "constant", "value": r, "ticks": 600},
              plant=NEAR_LINEAR)
    plant = ExponentialCompliance(1e-5, B_LINEAR)
    final = brentq(lambda y: plant.force(kp / B_LINEAR * (r - y)) - y, 0.0, r)
    assert_allclose(res.y[-50:], final, rtol=1e-4)
    assert_allclose(final, kp * r / (1 + kp), rtol=1e-2)  # steady-state error of P control, section 6.4


@pytest.mark.parametrize("kp", [1.1, 1.5])
def test_proportional_diverges_above_kp_1(kp):
    res = run({"kind": "proportional", "gain": kp / B_LINEAR}, {"kind": "constant", "value": 20.0, "ticks": 80},
              plant=NEAR_LINEAR)
    # roots of z^5 + KP: the distance from the equilibrium KP r / (1 + KP) is multiplied by -KP
    # every 5 ticks; the two windows are 55 ticks (11 periods of delay) apart. (Short: soon the
    # deflection is large enough for even a = 1e-5 to matter, which only speeds the growth.)
    x = np.abs(res.y - kp * 20.0 / (1 + kp))
    assert x[60:].max() > 0.95 * kp**11 * x[5:25].max()


# -- section 6.4: PI ----------------------------------------------------------------------------
def linearized_pi_kp(force_dn):
    """K P with the stiffness a F + b of eq. 27 at the operating force (thesis units)."""
    return 0.3 * (0.011 * force_dn + 0.17)


@pytest.mark.parametrize("force", [50, 150, 250])
def test_pi_stable_at_low_force(force):
    """Figure 30: the PI of figure 29 settles below the force where K (a F + b) reaches 0.97 (eq. 33)."""
    assert linearized_pi_kp(force) < 0.97
    res = run(PI_FIG29, step(force))
    assert tail_swing(res) < 0.02 * force  # still creeping up at 50 dN (figure 29: sluggish), not ringing
    assert abs(res.y[-1] - force) < 0.01 * force


@pytest.mark.parametrize("force", [350, 400])
def test_pi_oscillates_at_high_force(force):
    """Figure 30 A: above about 280 dN the same PI rings, growing into a limit cycle."""
    assert linearized_pi_kp(force) > 0.97
    high = run(PI_FIG29, step(force))
    low = run(PI_FIG29, step(50))
    assert tail_swing(high) > 1.0 * force  # an oscillation of the size of the force itself
    assert tail_swing(high) > 300 * tail_swing(low)
    assert tail_swing(high, 100) > 0.5 * np.ptp(high.y[600:700])  # sustained, not dying out


def test_pi_steady_state_error_to_a_ramp():
    """Figure 31: regulating zero force against a -5 % ramp leaves a constant positive error.

    A type-1 loop tracks a ramp of slope s (counts/tick) with e = s Ti / K; here
    s = 0.05 * 8.89 mm/s * 0.028 s / 0.03125 mm = 0.398 counts/tick, so e = 26.6 dN
    (the thesis measured about 30 dN).
    """
    res = run(PI_FIG29, {"kind": "constant", "value": 0, "ticks": 1024}, disturbance={"kind": "ramp", "grade": -5})
    slope = units.mm_to_counts(0.05 * CONTOUR_SPEED * units.SAMPLE_PERIOD)
    expected = slope * 20 / 0.3
    assert_allclose(res.metrics["steady_state_error"], expected, rtol=0.02)
    assert 20 < res.metrics["steady_state_error"] < 35
    e = res.y - res.r
    assert np.ptp(e[-200:]) < 0.05 * expected  # settled: the error does not keep growing


# -- section 6.8: nonlinear law ---------------------------------------------------------------------
@pytest.mark.parametrize("final", [25, 50, 75])
def test_nonlinear_step_exact_model_has_no_error(final):
    """With an exact model the law inverts the plant: no steady-state error, no overshoot."""
    res = run(NONLINEAR, step(final))
    assert abs(res.metrics["steady_state_error"]) < 1e-9
    assert res.metrics["max_error"] < 1e-9
    assert res.metrics["overshoot"] < 1e-9


def test_nonlinear_step_with_a_model_error_is_biased():
    """Figure 51: model a 0.011 b 0.17, plant a 0.014 b 0.17 -- the stiffer plant overshoots the step.

    On this noise-free pure-delay plant the bias is a transient: at equilibrium du = 0 forces
    psi = y = r (eq. 64-66 hold whatever the model), so the error decays within about a second.
    """
    exact = run(NONLINEAR, step(50))
    wrong = run(NONLINEAR, step(50), plant={"compliance": {"a": 0.014, "b": 0.17}})
    k0 = int(round(3.584 / units.SAMPLE_PERIOD))
    e = (wrong.y - wrong.r)[k0:k0 + 18]  # the half second after the step
    assert np.all(e > 0) and e.mean() > 2.0  # biased above the reference
    assert wrong.metrics["overshoot"] > 10 and exact.metrics["overshoot"] < 1e-9
    assert wrong.metrics["rms_error"] > 1e6 * max(exact.metrics["rms_error"], 1e-15)
    assert abs(wrong.metrics["steady_state_error"]) < 1e-6


def test_design2_oscillates_with_a_plant_stiffer_than_the_model():
    """Figure 48: plant a 0.02 b 0.2, model a 0.01 b 0.1; K = 1 (design #2) rings, K = 0.14 does not."""
    stiff_plant = {"compliance": {"a": 0.02, "b": 0.2}}
    soft_model = {"a": 0.01, "b": 0.1}
    k1 = run({"kind": "nonlinear", "gain": 1.0}, SINE_100, plant=stiff_plant, model=soft_model)
    design2 = run({"kind": "nonlinear_design2"}, SINE_100, plant=stiff_plant, model=soft_model)
    k014 = run(NONLINEAR, SINE_100, plant=stiff_plant, model=soft_model)
    assert_allclose(design2.y, k1.y, rtol=1e-12, atol=1e-9)
    assert roughness(k1) > 5 * roughness(k014)
    extrema = lambda res: int(np.sum(np.diff(np.sign(np.diff((res.y - res.r)[5:]))) != 0))
    assert extrema(k1) > 10 * extrema(k014)  # it reverses every few ticks
    # Figure 47: K = 0 is open loop, which overshoots badly when the plant is stiffer.
    k0 = run({"kind": "nonlinear", "gain": 0.0}, SINE_100, plant=stiff_plant, model=soft_model)
    assert k0.metrics["max_error"] > 10 * k014.metrics["max_error"]


def test_model_stiffer_than_plant_only_costs_tracking():
    """Figure 49 and eq. 59: a model stiffer than the plant gives tracking errors, not ringing;
    lower K trades those errors for robustness (section 6.8.8)."""
    soft_plant = {"compliance": {"a": 0.01, "b": 0.1}}
    stiff_model = {"a": 0.02, "b": 0.2}
    k1 = run({"kind": "nonlinear", "gain": 1.0}, SINE_100, plant=soft_plant, model=stiff_model)
    k014 = run(NONLINEAR, SINE_100, plant=soft_plant, model=stiff_model)
    k0 = run({"kind": "nonlinear", "gain": 0.0}, SINE_100, plant=soft_plant, model=stiff_model)
    assert k0.metrics["rms_error"] > k014.metrics["rms_error"] > k1.metrics["rms_error"]
    assert roughness(k1) < 0.2  # dN per tick: smooth


@pytest.mark.parametrize("force", [25, 100])
def test_ramp_sign_of_the_steady_state_error(force):
    """Section 6.8.9: negative ramps give a positive steady-state error, positive ramps a negative one,
    growing with the grade (table 4's 5, 10, 15 %)."""
    errors = {g: run(NONLINEAR, {"kind": "constant", "value": force, "ticks": 1024},
                     disturbance={"kind": "ramp", "grade": g}).metrics["steady_state_error"]
              for g in (-15, -10, -5, 5, 10, 15)}
    assert errors[-5] > 0 and errors[5] < 0
    assert errors[-15] > errors[-10] > errors[-5] > 0 > errors[5] > errors[10] > errors[15]
    pi = run(PI_FIG29, {"kind": "constant", "value": force, "ticks": 1024}, disturbance={"kind": "ramp", "grade": 5})
    assert pi.metrics["steady_state_error"] < 0  # "like a PI controller"


GAP_COUNTS = 50  # 1.56 mm between disk and work at u = 0


@pytest.mark.parametrize("law", [PI_FIG29, NONLINEAR, {"kind": "pi_gain_scheduled"}], ids=lambda l: l["kind"])
def test_integrating_laws_seek_the_surface_from_a_gap(law):
    """Section 6.4 and 6.8.8: with no initial contact an integrating law moves in until the force is reached."""
    res = run(law, step(50, step_time=0.5), plant={**THESIS, "gap": GAP_COUNTS})
    assert np.all(res.y[:18] == 0.0)
    assert abs(res.y[-1] - 50) < 0.1
    assert res.u[-1] > GAP_COUNTS


def test_non_integrating_laws_do_not_close_a_gap():
    """For contrast: P (u = K r = 15 counts) never reaches a 50-count gap; open loop touches but stays short."""
    p = run({"kind": "proportional", "gain": 0.3}, step(50, step_time=0.5), plant={**THESIS, "gap": GAP_COUNTS})
    assert np.all(p.y == 0.0)
    ol = run({"kind": "open_loop"}, step(50, step_time=0.5), plant={**THESIS, "gap": GAP_COUNTS})
    model = ExponentialCompliance(0.011, 0.17)
    assert_allclose(ol.y[-1], model.force(model.deflection(50.0) - GAP_COUNTS), rtol=1e-9)
    assert ol.y[-1] < 30

"""Appendix A, literally: the CTRL-C simulation of the nonlinear controller.

The program (tests/control/thesis.py, ``appendix_a``) runs in counts and dN with
n = 142 ticks of h = 0.028 s, r = 50 (1 - cos 3.14 k h), a plant m 0.02 / b 0.2 and a model
0.01 / 0.1 (the plant stiffer than the model, figure 48 A), gain 0.14. Its plant is one
exponential branch, which lets the workpiece pull; our plant does the same with
``contact="single_branch"`` and the law's model with ``branches="single"``.
"""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose

from grindforce.control.compliance import ExponentialCompliance
from grindforce.control.laws.nonlinear import Nonlinear
from grindforce.control.plant import Plant, PlantConfig
from grindforce.control.simulate import run_loop, simulate
from grindforce.control.spec import RunSpec

from .thesis import appendix_a

TICKS = 142
PLANT_STIFF = (0.02, 0.2)
MODEL_SOFT = (0.01, 0.1)


def program(plant=PLANT_STIFF, model=MODEL_SOFT, gain=0.14):
    r, y, u, yhat = appendix_a(n=TICKS, m=plant[0], b=plant[1], mmod=model[0], bmod=model[1], gain=gain)
    return np.array(r), np.array(y), np.array(u), np.array(yhat)


def spec(r, plant=PLANT_STIFF, model=MODEL_SOFT, *, contact="single_branch", branches="single", gain=0.14):
    return RunSpec.model_validate({
        "units": "thesis",
        "delay": 5,
        "plant": {"compliance": {"a": plant[0], "b": plant[1]}, "robot_delay": 4, "contact": contact},
        "model": {"a": model[0], "b": model[1], "branches": branches},
        "law": {"kind": "nonlinear", "gain": gain},
        "profile": {"kind": "samples", "values": list(r)},
    })


def test_simulate_reproduces_the_program():
    r, y, u, yhat = program()
    res = simulate(spec(r))
    assert res.units == "thesis"
    assert_allclose(res.r, r, rtol=0, atol=1e-12)
    assert_allclose(res.y, y, rtol=0, atol=1e-9)
    assert_allclose(res.position, u, rtol=0, atol=1e-9)  # the program's u is the applied position
    # The program's yhat is the predicted force psi (eq. 53), which it uses from tick 5 on. The
    # program knows r for 10 ticks past the end, we hold the last value (the look-ahead), so the
    # last n - 1 predictions, which include changes computed from r past the end, differ; y cannot.
    assert_allclose(res.psi[:-4], yhat[:-4], rtol=0, atol=1e-9)
    assert not np.allclose(res.psi[-4:], yhat[-4:])


def test_plant_and_law_directly_reproduce_the_program():
    """The same with the core's objects in thesis units (a 1/count, b dN/count, forces in dN)."""
    r, y, u, _ = program()
    plant = Plant(PlantConfig(ExponentialCompliance(*PLANT_STIFF), robot_delay=4, contact="single_branch"))
    law = Nonlinear(r, 5, ExponentialCompliance(*MODEL_SOFT, branches="single"), gain=0.14)
    out = run_loop(plant, law, np.zeros(TICKS), TICKS)
    assert_allclose(out["y"], y, rtol=0, atol=1e-9)
    assert_allclose(out["position"], u, rtol=0, atol=1e-9)


def test_program_force_goes_negative_and_contact_plant_departs_exactly_there():
    r, y, _, _ = program()
    first_negative = int(np.flatnonzero(y < 0)[0])
    assert 64 <= first_negative <= 70
    assert y.min() < -4.0  # the workpiece pulls by several dN (it cannot)
    res = simulate(spec(r, contact="contact", branches="symmetric"))
    assert np.all(res.y >= 0)
    assert_allclose(res.y[:first_negative], y[:first_negative], rtol=0, atol=1e-9)
    assert res.y[first_negative] == 0.0 and y[first_negative] < 0
    assert np.max(np.abs(res.y[first_negative:] - y[first_negative:])) > 1.0


@pytest.mark.parametrize("contact, branches", [
    ("single_branch", "single"), ("contact", "symmetric"), ("bilateral", "symmetric"),
    ("single_branch", "symmetric"), ("contact", "single"),
])
def test_model_stiffer_than_plant_never_pulls_and_every_variant_agrees(contact, branches):
    """Plant 0.01/0.1, model 0.02/0.2 (figure 49's case): only tracking errors, no negative force."""
    r, y, _, _ = program(plant=MODEL_SOFT, model=PLANT_STIFF)
    assert np.all(y >= 0)
    res = simulate(spec(r, plant=MODEL_SOFT, model=PLANT_STIFF, contact=contact, branches=branches))
    assert_allclose(res.y, y, rtol=0, atol=1e-9)


@pytest.mark.parametrize("params", [PLANT_STIFF, MODEL_SOFT])
def test_exact_model_has_no_error_after_the_first_n_ticks(params):
    r, y, _, _ = program(plant=params, model=params)
    assert_allclose(y[5:], r[5:], rtol=0, atol=1e-10)
    assert np.max(np.abs(y[:5] - r[:5])) > 1.0  # nothing has arrived yet during the first n ticks
    for contact, branches in [("single_branch", "single"), ("contact", "symmetric")]:
        res = simulate(spec(r, plant=params, model=params, contact=contact, branches=branches))
        assert_allclose(res.y[5:], res.r[5:], rtol=0, atol=1e-10)
        assert_allclose(res.y, y, rtol=0, atol=1e-10)

"""The dry run (grindforce.control.dryrun): the pass on the identified cell, judged by the worker's safety supervisor."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

from grindforce.control import units
from grindforce.control.compliance import preset
from grindforce.control.dryrun import IdentifiedModel, dry_run, identified_model, nominal_response_taps
from grindforce.control.plant import PlantConfig
from grindforce.control.simulate import simulate, tracking_metrics
from grindforce.control.spec import PlantSpec, RunSpec
from grindforce.loop.safety import SafetyLimits, SafetySupervisor
from grindforce.sysid.cell_model import identify_simulated

LAW = {"kind": "nonlinear", "gain": 0.14}
SINE = {"kind": "sinusoid", "amplitude": 10.0, "offset": 0.0, "frequency": 0.13951, "ticks": 400}


def spec_on(plant: dict, **kw) -> RunSpec:
    return RunSpec.model_validate({"plant": plant, "law": LAW, "profile": SINE, **kw})


def test_on_a_model_equal_to_the_cell_it_is_the_simulation_of_the_pass():
    """Identified exactly (the ideal cell: 4-tick robot, the plant's compliance, no noise), the dry run's loop is
    simulate's, tick for tick."""
    spec = spec_on({"compliance": {"preset": "thesis-a0.012-b0.2"}}, model={"preset": "thesis-a0.011-b0.17"})
    c = preset("thesis-a0.012-b0.2")
    model = IdentifiedModel(a=c.a, b=c.b, robot_delay_s=4 * units.SAMPLE_PERIOD, noise_std=0.0)
    dry = dry_run(spec, model)
    sim = simulate(spec)
    assert_allclose(dry.y, sim.y, rtol=0, atol=1e-12)
    assert_allclose(dry.u, sim.u, rtol=0, atol=1e-12)
    assert_allclose(dry.error, sim.y - sim.r, rtol=0, atol=1e-12)
    # the one metric definition, over the same samples
    expected = tracking_metrics(sim.t, sim.r, sim.y, spec.delay, force_cap=spec.force_cap, true_force=sim.force)
    assert dry.metrics == pytest.approx(expected)
    assert dry.trip is None and dry.ok and dry.ticks_run == dry.ticks == SINE["ticks"]


@pytest.fixture(scope="module")
def measured():
    """The measured cell, identified by the console's two experiments (simulated offline)."""
    plant = PlantSpec(preset="measured-cell")
    return plant, identify_simulated(plant)


def test_the_identified_response_is_the_cells(measured):
    plant, model = measured
    truth = plant.build("product")
    f = np.array([0.14, 0.28, 0.56, 1.12, 2.23, 4.46, 8.9])
    got = model.plant_config().frequency_response(f)
    want = truth.frequency_response(f)
    assert_allclose(np.abs(got), np.abs(want), atol=0.03)  # the servo's creep too (64 taps)
    assert_allclose(np.angle(got / want), 0.0, atol=np.deg2rad(3.0))
    assert model.a == pytest.approx(truth.compliance.a, rel=0.03) and model.b == pytest.approx(truth.compliance.b, rel=0.03)
    assert model.hysteresis == pytest.approx(truth.hysteresis, abs=0.01)  # beta, not the relative gap 2 beta
    assert model.sensor_filter == truth.sensor_filter and model.noise_std == truth.noise_std
    assert model.quantize_counts is True


@pytest.mark.parametrize("profile", [
    {"kind": "sinusoid", "amplitude": 10.0, "offset": 0.0, "frequency": 0.13951, "ticks": 1024},
    {"kind": "sinusoid", "amplitude": 5.0, "offset": 0.0, "frequency": 1.11607, "ticks": 1024},
    {"kind": "step", "initial": 0.0, "final": 5.0, "step_time": 3.584, "ticks": 1024},
])
def test_the_predicted_rms_is_within_20_percent_of_the_simulated_pass(measured, profile):
    plant, model = measured
    spec = RunSpec.model_validate({"plant": plant.model_dump(), "law": LAW, "profile": profile})
    predicted = dry_run(spec, model).metrics["rms_error"]
    actual = simulate(spec).metrics["rms_error"]  # the cell itself (noise seed 0; the prediction's is 1)
    assert predicted == pytest.approx(actual, rel=0.2)


def test_the_worker_safety_supervisor_trips_the_prediction():
    spec = spec_on({"preset": "thesis-ideal"})
    model = identified_model(frf=None, compliance=None, nominal=spec.plant.build("product"), noise_std=0.0)
    dry = dry_run(spec, model, safety=SafetySupervisor(SafetyLimits(max_step=0.05)))
    # eq. 47: the open-loop start's first command is R(r_(n)) at once, far above 0.05 mm
    assert dry.trip["cause"] == "step_limit" and dry.trip["tick"] == 0 and dry.trip["values"]["max_step"] == 0.05
    assert dry.ticks_run == 1 and not dry.ok
    assert math.isnan(dry.u[0]) and np.all(np.isnan(dry.y[1:]))  # not sent: the pass ends at the trip
    capped = dry_run(spec, model, safety=SafetySupervisor(SafetyLimits(force_cap=12.0)), force_cap=12.0)
    assert capped.trip["cause"] == "force_cap" and capped.y[capped.trip["tick"]] > 12.0
    assert capped.metrics["peak_force"] > 12.0 and capped.ticks_run == capped.trip["tick"] + 1
    window = dry_run(spec, model, safety=SafetySupervisor(SafetyLimits(max_correction=1.0)))
    assert window.trip["cause"] == "correction_window"
    assert dry_run(spec, model, safety=SafetySupervisor(SafetyLimits())).trip is None


def test_contact_lost_when_the_work_falls_away():
    # the work steps 8 mm away at tick 200 (10 N deflects the disk 5.7 mm): the disk leaves it until the law catches up
    speed = 8.89
    s = 200 * units.SAMPLE_PERIOD * speed
    dist = {"kind": "samples", "positions": [0.0, s, s + 0.01, 1e4], "offsets": [0.0, 0.0, 8.0, 8.0]}
    spec = spec_on({"preset": "thesis-ideal"}, profile={"kind": "constant", "value": 10.0, "ticks": 400},
                   disturbance=dist)
    model = identified_model(frf=None, compliance=None, nominal=spec.plant.build("product"), noise_std=0.0)
    dry = dry_run(spec, model)
    lost = dry.contact_loss
    # the first command reaches the work n ticks in (eq. 69's open-loop start)
    assert lost["lost"] and lost["first_contact_tick"] == spec.delay and 200 <= lost["first_tick"] <= 202
    assert lost["ticks"] >= 3
    assert not dry.ok and "contact lost" in dry.summary()
    flat = dry_run(spec_on({"preset": "thesis-ideal"}, profile={"kind": "constant", "value": 10.0, "ticks": 400}), model)
    assert flat.contact_loss == {"lost": False, "ticks": 0, "first_tick": None, "first_contact_tick": spec.delay}


def test_the_law_on_the_stability_map():
    spec = spec_on({"preset": "thesis-ideal"}, model={"preset": "thesis-a0.011-b0.17"})
    c = preset("thesis-a0.011-b0.17")
    exact = IdentifiedModel(a=c.a, b=c.b, robot_delay_s=4 * units.SAMPLE_PERIOD, noise_std=0.0)
    st = dry_run(spec, exact).stability
    # a perfect model: poles 0 and 1 - K (section 6.8)
    assert st["stiffness_ratio"] == pytest.approx(1.0) and st["delay_mismatch"] == 0
    assert st["linearised_radius"] == pytest.approx(1 - 0.14) and st["stable"] is True and st["value"] == 0.14
    late = dataclasses.replace(exact, robot_delay_s=6 * units.SAMPLE_PERIOD, a=2 * c.a, b=2 * c.b)
    st2 = dry_run(spec, late).stability
    assert st2["delay_mismatch"] == 2 and st2["stiffness_ratio"] == pytest.approx(2.0)
    assert st2["linearised_radius"] > st["linearised_radius"]


def test_the_nominal_response_is_the_cells_robot():
    cfg = PlantSpec(preset="measured-cell").build("product")
    f = np.array([0.5, 1.1, 2.2, 4.5, 8.9])
    taps = PlantConfig(compliance=cfg.compliance, response_taps=nominal_response_taps(cfg))
    assert_allclose(taps.frequency_response(f), cfg.frequency_response(f), atol=2e-3)
    ideal = PlantSpec(preset="thesis-ideal").build("product")
    assert nominal_response_taps(ideal) == (0.0, 0.0, 0.0, 0.0, 1.0)


def test_the_model_round_trips_through_json_and_bad_ones_are_named(measured):
    _, model = measured
    again = IdentifiedModel.from_dict(model.to_dict())
    assert again == model
    for bad, name in [({"a": -1.0, "b": 1.0}, "model.a"), ({"a": 1.0}, "model.b"),
                      ({"a": 1.0, "b": 1.0, "noise_std": float("nan")}, "model.noise_std"),
                      ({"a": 1.0, "b": 1.0, "surprise": 1}, "surprise"),
                      ({"a": 1.0, "b": 1.0, "hysteresis": 1.5}, "model.hysteresis")]:
        with pytest.raises(ValueError, match=name):
            IdentifiedModel.from_dict(bad)
    with pytest.raises(ValueError, match="unit DC gain"):
        IdentifiedModel.from_dict({"a": 1.0, "b": 1.0, "response_taps": [0.5, 0.2]})


def test_response_taps_are_checked():
    c = preset("thesis-a0.011-b0.17")
    with pytest.raises(ValueError, match="finite"):
        PlantConfig(compliance=c, response_taps=(float("nan"), 1.0))
    with pytest.raises(ValueError, match="roll_off"):
        PlantConfig(compliance=c, roll_off=True, response_taps=(0.0, 1.0))
    assert_allclose(PlantConfig(compliance=c, response_taps=(0.25, 0.75)).kernel(), [0.25, 0.75])


def test_a_law_beyond_any_float_trips_non_finite_and_its_figures_are_json():
    """PI with an integral time of 5e-324 ticks: infinite gains. The check calls it unstable (no LinAlgError), the
    supervisor trips the first non-finite correction, and the prediction holds no NaN or infinity."""
    import json

    from grindforce.control.precheck import pre_start_check

    spec = RunSpec.model_validate({"law": {"kind": "pi", "gain": 0.09375, "integral_time": 5e-324}, "profile": SINE})
    assert pre_start_check(spec, 45.0).checks[1].ok is False
    model = identified_model(frf=None, compliance=None, nominal=spec.plant.build("product"))
    dry = dry_run(spec, model, safety=SafetySupervisor(SafetyLimits()))
    assert dry.trip["cause"] == "non_finite" and dry.stability["stable"] is False
    out = dry.to_dict()
    json.dumps(out, allow_nan=False)
    assert out["stability"]["linearised_radius"] is None


def test_at_the_cells_period_the_exact_model_is_the_simulation_of_the_pass_at_4_ms():
    """Issue 15: the dry run runs at the cell's period (here 4 ms): with the model exact it is simulate's loop at
    4 ms tick for tick, its metrics over the same samples, its time axis in 4 ms steps."""
    spec = spec_on({"compliance": {"preset": "thesis-a0.012-b0.2"}}, model={"preset": "thesis-a0.011-b0.17"},
                   period_s=0.004)
    c = preset("thesis-a0.012-b0.2")
    # the plant's 4-tick robot counts ticks of the cell: 16 ms at 4 ms
    model = IdentifiedModel(a=c.a, b=c.b, robot_delay_s=4 * 0.004, noise_std=0.0, period_s=0.004)
    dry = dry_run(spec, model)
    sim = simulate(spec)
    assert dry.ticks == sim.y.size == round(SINE["ticks"] * 0.028 / 0.004)
    assert_allclose(dry.y, sim.y, rtol=0, atol=1e-12)
    assert_allclose(dry.u, sim.u, rtol=0, atol=1e-12)
    expected = tracking_metrics(sim.t, sim.r, sim.y, spec.delay, force_cap=spec.force_cap, true_force=sim.force,
                                period=0.004)
    assert dry.metrics == pytest.approx(expected)
    assert dry.to_dict()["traces"]["t"][1] == pytest.approx(0.004)


def test_a_model_at_another_period_than_the_pass_is_refused():
    spec = spec_on({"preset": "thesis-ideal"}, period_s=0.004)
    c = preset("thesis-a0.011-b0.17")
    with pytest.raises(ValueError, match="period_s: the identified model is at 28 ms, the pass at 4 ms"):
        dry_run(spec, IdentifiedModel(a=c.a, b=c.b, noise_std=0.0))
    with pytest.raises(ValueError, match="model.period_s"):
        IdentifiedModel.from_dict({"a": c.a, "b": c.b, "period_s": 0.0001})


def test_the_measured_cell_identified_at_4_ms_predicts_its_4_ms_pass():
    """The console's two experiments at 4 ms (the cell's period) and the dry run at 4 ms: the response's taps are
    fitted at 4 ms (a 28 ms model would be 7 times too slow), the predicted RMS within 20 % of the cell's."""
    plant = PlantSpec(preset="measured-cell")
    model = identify_simulated(plant, period=0.004)
    assert model.period_s == 0.004
    truth = plant.build("product", 0.004)
    f = np.array([0.28, 1.12, 4.46])
    assert_allclose(np.abs(model.plant_config().frequency_response(f)), np.abs(truth.frequency_response(f)), atol=0.05)
    spec = RunSpec.model_validate({"plant": plant.model_dump(), "law": LAW, "period_s": 0.004,
                                   "profile": {"kind": "sinusoid", "amplitude": 10.0, "offset": 0.0,
                                               "frequency": 0.13951, "ticks": 400}})
    predicted = dry_run(spec, model).metrics["rms_error"]
    assert predicted == pytest.approx(simulate(spec).metrics["rms_error"], rel=0.2)

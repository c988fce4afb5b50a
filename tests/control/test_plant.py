"""The simulated plant: delay, compliance and the options that make it behave like the cell.

Table 3's frequencies and magnitudes are section 4's sinusoidal tests (test 1: position 3,
no payload): 0.90/0.83/0.65/0.45 at 1.116/2.232/4.464/8.929 Hz, phase close to a 0.1 s delay.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal
from scipy import signal

from grindforce.control import units
from grindforce.control.compliance import ExponentialCompliance, preset
from grindforce.control.plant import Plant, PlantConfig, lagrange_fractional_delay
from grindforce.control.spec import PlantSpec

T = units.SAMPLE_PERIOD
COMPLIANCE = preset("thesis-a0.011-b0.17")
TABLE3_HZ = np.array([1.116, 2.232, 4.464, 8.929])
TABLE3_TEST1_MAG = np.array([0.90, 0.83, 0.65, 0.45])
TABLE3_01S_PHASE_DEG = np.array([-40.2, -80.4, -160.7, -321.4])  # row *1, the 0.1 s delay model


def drive(plant: Plant, u, d=None):
    """Run the tick order of the loop: y_k = sample(d_k), then send(u_k). Returns y, position, force."""
    u = np.asarray(u, dtype=float)
    ticks = u.shape[-1]
    d = np.zeros_like(u) if d is None else np.asarray(d, dtype=float)
    y, pos, force = [], [], []
    for k in range(ticks):
        if u.ndim == 1:
            y.append(plant.sample(float(d[k])))
            plant.send(float(u[k]))
        else:
            y.append(plant.sample(d[:, k]))
            plant.send(u[:, k])
        pos.append(plant.position)
        force.append(plant.force)
    return tuple(np.stack(x, axis=-1) if u.ndim == 2 else np.asarray(x) for x in (y, pos, force))


def delayed(u, ticks):
    out = np.zeros_like(u)
    out[ticks:] = u[: u.size - ticks]
    return out


def sine_amplitude(x, f_hz):
    """Least-squares amplitude of the f_hz component of x (sampled every T)."""
    k = np.arange(x.size)
    basis = np.column_stack([np.sin(2 * np.pi * f_hz * k * T), np.cos(2 * np.pi * f_hz * k * T), np.ones(x.size)])
    coef, *_ = np.linalg.lstsq(basis, x, rcond=None)
    return math.hypot(coef[0], coef[1])


# -- nominal plant -------------------------------------------------------------------------
@pytest.mark.parametrize("robot_delay", [0, 1, 4, 6])
def test_nominal_delay_sample_then_send(robot_delay):
    """A command sent at tick k reaches the compliance at k + robot_delay + 1 (the interface tick)."""
    cfg = PlantConfig(COMPLIANCE, robot_delay=robot_delay, contact="bilateral")
    assert cfg.loop_delay == robot_delay + 1
    u = np.random.default_rng(1).uniform(-2, 10, 60)
    y, pos, force = drive(Plant(cfg), u)
    expected_pos = delayed(u, robot_delay + 1)
    assert_array_equal(pos, expected_pos)
    assert_allclose(y, COMPLIANCE.force(expected_pos), rtol=1e-15, atol=0)
    assert_array_equal(y, force)


def test_impulse_seen_after_five_ticks_on_the_thesis_plant():
    cfg = PlantConfig(COMPLIANCE)  # robot_delay 4: the loop sees 5 (section 6.2)
    u = np.zeros(12)
    u[2] = 1.0
    y, _, _ = drive(Plant(cfg), u)
    assert np.flatnonzero(y).tolist() == [7]
    assert_allclose(y[7], COMPLIANCE.force(1.0), rtol=1e-15)


def test_disturbance_subtracts_from_the_deflection():
    """Delta_k = u_(k-n) - d_k: d > 0 means the work lies farther away."""
    cfg = PlantConfig(COMPLIANCE, contact="bilateral")
    u = np.full(20, 5.0)
    d = np.linspace(-1, 1, 20)
    y, pos, _ = drive(Plant(cfg), u, d)
    assert_allclose(y[5:], COMPLIANCE.force(5.0 - d[5:]), rtol=1e-14)
    assert_array_equal(pos[5:], 5.0)


@pytest.mark.parametrize("contact", ["contact", "bilateral", "single_branch"])
def test_contact_modes_when_lifted_off(contact):
    """The work cannot pull ("contact"), unless the plant is asked to pull like eq. 67 or appendix A."""
    cfg = PlantConfig(COMPLIANCE, robot_delay=0, contact=contact)
    u = np.linspace(-20, 20, 81)
    y, pos, _ = drive(Plant(cfg), u)
    delta = delayed(u, 1)
    single = ExponentialCompliance(COMPLIANCE.a, COMPLIANCE.b, "single")
    expected = {
        "contact": np.where(delta > 0, COMPLIANCE.force(delta), 0.0),
        "bilateral": COMPLIANCE.force(delta),
        "single_branch": single.force(delta),
    }[contact]
    assert_allclose(y, expected, rtol=1e-14, atol=0)
    lifted = delta < 0
    if contact == "contact":
        assert np.all(y[lifted] == 0.0)
    else:
        assert np.all(y[lifted] < 0)
    if contact == "single_branch":
        assert np.all(y > -COMPLIANCE.b / COMPLIANCE.a)  # the branch's asymptote
    assert_allclose(y[~lifted], COMPLIANCE.force(delta[~lifted]), rtol=1e-14)  # all agree in contact


def test_gap_delays_contact():
    """An initial gap g: no force until u exceeds g, then P(u - g)."""
    gap = 1.5
    cfg = PlantConfig(COMPLIANCE, gap=gap)
    u = np.linspace(0, 4, 50)
    y, pos, _ = drive(Plant(cfg), u)
    p = delayed(u, 5)
    assert_allclose(y, np.where(p > gap, COMPLIANCE.force(p - gap), 0.0), rtol=1e-14)
    assert np.all(y[p <= gap] == 0) and np.all(y[p > gap] > 0)


# -- fractional delay ------------------------------------------------------------------------
def test_fractional_delay_kernel_matches_a_pure_delay_at_table3_frequencies():
    """0.1 s = 3.571 ticks (table 3, row *1): |H - exp(-j w D)| below 1e-3 up to 4.5 Hz, 0.03 at 8.9 Hz."""
    D = 0.1 / T
    cfg = PlantConfig(COMPLIANCE, robot_delay=D)
    H = cfg.frequency_response(TABLE3_HZ)
    ideal = np.exp(-2j * np.pi * TABLE3_HZ * T * D)
    assert np.all(np.abs(H - ideal)[:3] < 1e-3)
    assert abs(H[3] - ideal[3]) < 0.03
    phase = np.degrees(np.unwrap(np.angle(H)))
    assert_allclose(phase, TABLE3_01S_PHASE_DEG, atol=0.5)
    assert_allclose(cfg.kernel().sum(), 1.0, rtol=1e-12)  # unit DC gain


@pytest.mark.parametrize("delay", [0.0, 1.0, 3.0, 4.0, 7.0])
def test_integer_delay_kernel_is_an_impulse(delay):
    h = lagrange_fractional_delay(delay)
    assert h.size == int(delay) + 1 and h[-1] == 1.0 and h.sum() == 1.0


@pytest.mark.parametrize("delay", [-0.5, math.nan, math.inf])
def test_fractional_delay_rejects_bad_delays(delay):
    with pytest.raises(ValueError, match="delay must be finite and >= 0"):
        lagrange_fractional_delay(delay)


def test_point_one_second_robot_delay_in_the_time_domain():
    """PlantSpec(robot_delay_s=0.1): the loop sees 0.1 s plus the interface tick."""
    cfg = PlantSpec(robot_delay_s=0.1, contact="bilateral").build("product")
    assert_allclose(cfg.robot_delay, 0.1 / T)
    f = 1.116
    k = np.arange(300)
    u = 2.0 + np.sin(2 * np.pi * f * k * T)
    y, pos, _ = drive(Plant(cfg), u)
    expected = 2.0 + np.sin(2 * np.pi * f * (k * T - 0.1 - T))
    assert_allclose(pos[20:], expected[20:], atol=1e-4)
    # ... which is exactly the kernel applied to the commands sent so far (scipy as reference).
    assert_allclose(pos[1:], signal.lfilter(cfg.kernel(), 1.0, u)[:-1] + 0.0, atol=1e-12)


# -- roll-off -------------------------------------------------------------------------------
def test_roll_off_magnitudes_near_table3_with_linear_phase():
    """Magnitudes within 0.07 of table 3's test 1; phase exactly that of the pure robot delay."""
    cfg = PlantConfig(COMPLIANCE, robot_delay=4, roll_off=True)
    H = cfg.frequency_response(TABLE3_HZ)
    mag = np.abs(H)
    assert_allclose(mag, TABLE3_TEST1_MAG, atol=0.07)
    assert np.all(np.diff(mag) < 0)
    residual_phase = np.angle(H * np.exp(2j * np.pi * TABLE3_HZ * T * 4))
    assert_allclose(residual_phase, 0.0, atol=1e-12)
    assert_allclose(np.abs(cfg.frequency_response([0.0])), 1.0, rtol=1e-12)


@pytest.mark.parametrize("f_hz", TABLE3_HZ)
def test_roll_off_in_the_time_domain(f_hz):
    """A commanded sinusoid reaches the compliance with the kernel's magnitude (steady state)."""
    cfg = PlantConfig(COMPLIANCE, robot_delay=4, roll_off=True, contact="bilateral")
    k = np.arange(400)
    u = 3.0 + np.sin(2 * np.pi * f_hz * k * T)
    _, pos, _ = drive(Plant(cfg), u)
    assert_allclose(sine_amplitude(pos[50:], f_hz), abs(cfg.frequency_response([f_hz])[0]), rtol=1e-9)
    assert_allclose(pos[1:], signal.lfilter(cfg.kernel(), 1.0, u)[:-1], atol=1e-12)


def test_roll_off_needs_room_for_a_causal_filter():
    with pytest.raises(ValueError, match="roll_off needs robot_delay >= 2"):
        PlantConfig(COMPLIANCE, robot_delay=1.5, roll_off=True)


def test_roll_off_with_the_thesis_0_1_s_delay():
    """The measured cell of table 3: a 0.1 s delay (3.571 ticks) with the roll-off, in one causal FIR."""
    from grindforce.control.plant import ROLL_OFF_TAPS

    delay = 0.1 / T
    cfg = PlantConfig(COMPLIANCE, robot_delay=delay, roll_off=True)
    f = np.array([1.11607, 2.23214, 4.46429, 8.92857])
    h = cfg.frequency_response(f)
    w = 2 * np.pi * f * T
    roll = np.abs(np.exp(-1j * np.outer(w, np.arange(ROLL_OFF_TAPS.size))) @ ROLL_OFF_TAPS)
    assert_allclose(np.abs(h), roll, atol=0.035)
    phase = np.degrees(np.unwrap(np.angle(h)))
    assert_allclose(phase, [-40.2, -80.4, -160.7, -321.4], atol=0.5)  # table 3 row *1
    assert_allclose(cfg.kernel().sum(), 1.0, atol=1e-12)  # unit static gain: positions are reached


# -- quantization, noise, sensor resolution -----------------------------------------------------
def test_command_quantization_to_whole_counts():
    cfg = PlantConfig(COMPLIANCE, robot_delay=0, quantize_counts=True, contact="bilateral")
    u = np.array([0.05, 0.01, -0.02, 0.03125, 1.0, 0.109375 + 1e-9, 2.3])
    _, pos, _ = drive(Plant(cfg), u)
    sent = pos[1:]
    assert_allclose(sent[:5], [0.0625, 0.0, -0.03125, 0.03125, 1.0], rtol=0, atol=1e-15)
    counts = sent / 0.03125
    assert_allclose(counts, np.round(counts), rtol=0, atol=1e-9)
    assert np.all(np.abs(sent - u[:-1]) <= 0.03125 / 2 + 1e-12)


def test_sensor_noise_std_and_seed():
    u = np.full(4005, 8.0)
    cfg = PlantConfig(COMPLIANCE, noise_std=0.5, seed=7)
    y, _, force = drive(Plant(cfg), u)
    noise = (y - force)[5:]
    assert_allclose(np.std(noise), 0.5, rtol=0.05)  # about 4.5 standard errors of the estimate
    assert abs(np.mean(noise)) < 4 * 0.5 / math.sqrt(noise.size)
    assert np.all(force[5:] == COMPLIANCE.force(8.0))  # the true force is noise-free
    y_again, _, _ = drive(Plant(cfg), u)
    assert_array_equal(y, y_again)
    y_other, _, _ = drive(Plant(PlantConfig(COMPLIANCE, noise_std=0.5, seed=8)), u)
    assert not np.allclose(y, y_other)


def test_sensor_resolution():
    """The thesis' sensor reported whole dN: 0.1 N steps."""
    cfg = PlantConfig(COMPLIANCE, sensor_resolution=0.1, noise_std=0.3, seed=3)
    u = np.linspace(0, 20, 300)
    y, _, force = drive(Plant(cfg), u)
    steps = y / 0.1
    assert_allclose(steps, np.round(steps), rtol=0, atol=1e-9)
    assert np.ptp(y) > 1.0  # not trivially zero
    noisy = drive(Plant(PlantConfig(COMPLIANCE, noise_std=0.3, seed=3)), u)[0]
    assert np.all(np.abs(y - noisy) <= 0.05 + 1e-12)  # rounding of the same noisy reading


# -- hysteresis (figures 18-19) ------------------------------------------------------------
def test_hysteresis_loading_above_unloading():
    beta, width = 0.2, 0.5
    cfg = PlantConfig(COMPLIANCE, robot_delay=0, hysteresis=beta, hysteresis_width=width)
    up = np.linspace(0, 10, 201)
    u = np.concatenate([up, up[::-1][1:], up[1:]])
    y, pos, force = drive(Plant(cfg), u)
    delta = pos
    nominal = COMPLIANCE.force(np.maximum(delta, 0))
    assert np.all(force <= nominal * (1 + beta) + 1e-12) and np.all(force >= nominal * (1 - beta) - 1e-12)
    load = slice(1, 202)  # delta rising 0 -> 10
    unload = slice(202, 402)  # delta falling 10 -> 0
    grid = np.linspace(1.0, 9.0, 33)  # more than one hysteresis width from the turning points
    f_load = np.interp(grid, delta[load], force[load])
    f_unload = np.interp(grid, delta[unload][::-1], force[unload][::-1])
    assert np.all(f_load > f_unload)
    # Zero deflection gives zero force on both branches.
    zero_ticks = np.flatnonzero(delta == 0.0)
    assert zero_ticks.size >= 2 and np.all(force[zero_ticks] == 0.0)
    # Once saturated the branches are (1 +- beta) P.
    assert_allclose(f_load[grid > 2], (1 + beta) * COMPLIANCE.force(grid[grid > 2]), rtol=1e-12)
    assert_allclose(f_unload[grid < 8], (1 - beta) * COMPLIANCE.force(grid[grid < 8]), rtol=1e-12)


def test_no_hysteresis_by_default():
    cfg = PlantConfig(COMPLIANCE, robot_delay=0)
    up = np.linspace(0, 10, 51)
    u = np.concatenate([up, up[::-1]])
    _, pos, force = drive(Plant(cfg), u)
    assert_allclose(force, COMPLIANCE.force(pos), rtol=1e-15)


# -- scalar and batch -------------------------------------------------------------------------
@pytest.mark.parametrize("options", [
    {},
    {"contact": "bilateral"},
    {"contact": "single_branch"},
    {"robot_delay": 0.1 / T},
    {"roll_off": True, "robot_delay": 5.3},
    {"quantize_counts": True},
    {"sensor_resolution": 0.1},
    {"hysteresis": 0.15, "hysteresis_width": 0.3},
    {"gap": 0.7},
], ids=lambda o: ",".join(o) or "nominal")
def test_batch_rows_equal_scalar_plants(options):
    cfg = PlantConfig(COMPLIANCE, **options)
    rng = np.random.default_rng(5)
    u = np.cumsum(rng.normal(0.0, 0.4, (3, 80)), axis=1)
    d = rng.normal(0.0, 0.1, (3, 80))
    yb, pb, fb = drive(Plant(cfg, shape=(3,)), u, d)
    for i in range(3):
        ys, ps, fs = drive(Plant(cfg), u[i], d[i])
        assert_allclose(yb[i], ys, rtol=1e-14, atol=1e-14)
        assert_allclose(pb[i], ps, rtol=1e-14, atol=1e-14)
        assert_allclose(fb[i], fs, rtol=1e-14, atol=1e-14)


def test_batch_with_per_pass_compliance():
    a = np.array([0.32, 0.352, 0.64])
    b = np.array([0.32, 0.544, 0.64])
    cfg = PlantConfig(ExponentialCompliance(a, b), contact="bilateral")
    u = np.tile(np.linspace(-3, 6, 30), (3, 1))
    yb, _, _ = drive(Plant(cfg, shape=(3,)), u)
    for i in range(3):
        ys, _, _ = drive(Plant(PlantConfig(ExponentialCompliance(float(a[i]), float(b[i])), contact="bilateral")), u[i])
        assert_allclose(yb[i], ys, rtol=1e-14)


@pytest.mark.parametrize("kw, match", [
    ({"robot_delay": -1}, "robot_delay"), ({"robot_delay": math.nan}, "robot_delay"),
    ({"contact": "glued"}, "contact"), ({"noise_std": -0.1}, "noise_std"), ({"gap": math.nan}, "gap"),
    ({"hysteresis": 1.0}, "hysteresis must be < 1"), ({"hysteresis_width": 0.0}, "hysteresis_width"),
    ({"sensor_resolution": -1.0}, "sensor_resolution"),
])
def test_config_validation_names_the_field(kw, match):
    with pytest.raises(ValueError, match=match):
        PlantConfig(COMPLIANCE, **kw)

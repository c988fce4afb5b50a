"""Emulator parts that need no process: fault schedules, the plant behind a robot, the sensor front end, the pty."""

from __future__ import annotations

import pytest
from numpy.testing import assert_allclose

from grindforce.cell.transport import SerialTransport
from grindforce.cli import main
from grindforce.control.simulate import build, simulate
from grindforce.control.spec import RunSpec
from grindforce.emulators._common import Fault, FaultPlan, PlantDriver, PtyPort, SensorFrontEnd

SPEC = RunSpec.model_validate({
    "law": {"kind": "nonlinear", "gain": 0.14},
    "profile": {"kind": "sinusoid", "amplitude": 5.0, "offset": 5.0, "frequency": 0.27902, "ticks": 120},
    "disturbance": {"kind": "ramp", "grade": -5},
})


def test_fault_plan_parses_and_covers():
    plan = FaultPlan.parse(["robot:late@10:3", "sensor:stop@20:0"], {"robot": ("late",), "sensor": ("stop",)})
    assert plan.faults == [Fault("robot", "late", 10, 3), Fault("sensor", "stop", 20, 0)]
    assert [plan.active("robot", "late", i) for i in (9, 10, 12, 13)] == [False, True, True, False]
    assert plan.active("sensor", "stop", 10**6) and not plan.active("sensor", "stop", 19)
    assert not plan.active("robot", "stop", 20)


@pytest.mark.parametrize("spec,reason", [
    ("robot:late", "expected LINK:KIND@START"),
    ("robot:late@x", "expected LINK:KIND@START"),
    ("arm:late@1", "link must be one of robot"),
    ("robot:stop@1", "robot faults are late"),
    ("robot:late@-1", ">= 0"),
])
def test_fault_plan_names_the_bad_spec(spec, reason):
    with pytest.raises(ValueError, match=reason):
        FaultPlan.parse([spec], {"robot": ("late",)})


def test_cli_reports_a_bad_fault_without_starting(capsys):
    assert main(["emulate", "valii", "--fault", "robot:explode@3"]) == 2
    assert "robot faults are silence, late" in capsys.readouterr().err


def test_rsi_plant_sampled_at_the_ticks_is_the_simulators_plant():
    """28 ms ticks of 7 RSI cycles, each tick's correction spread over the 6 cycles before the next one."""
    driver = PlantDriver.from_spec(SPEC, 0.004, 7)
    assert driver.config.robot_delay == 28.0
    _, controller, r, _ = build(SPEC)
    driver.start_pass()
    y, korr, target = [], 0.0, 0.0
    for k in range(r.size):
        for j in range(7):  # cycle 7k + j
            force = driver.sample()
            if j == 0:
                y.append(force)
                target = controller.step(k, force)
            else:
                korr += (target - korr) / (7 - j)
            driver.apply(korr)
    assert_allclose(y, simulate(SPEC).y, rtol=0, atol=1e-12)


def test_valii_plant_is_the_plant_of_the_spec():
    driver = PlantDriver.from_spec(SPEC, 0.028)
    assert driver.config.robot_delay == 4.0
    _, controller, r, _ = build(SPEC)
    driver.start_pass()
    y = []
    for k in range(r.size):
        y.append(driver.sample())
        driver.apply(controller.step(k, y[-1]))
    assert_allclose(y, simulate(SPEC).y, rtol=0, atol=1e-12)


def test_roll_off_cannot_run_at_a_faster_robot_cycle():
    spec = SPEC.model_copy(update={"plant": SPEC.plant.model_copy(update={"roll_off": True})})
    with pytest.raises(ValueError, match="roll_off"):
        PlantDriver.from_spec(spec, 0.004, 7)


def test_sensor_front_end_bias_removes_the_offsets():
    front = SensorFrontEnd(offsets=(1, 2, 3, 4, 5, 6))
    front.force = 2.5
    assert_allclose(front.reading(), [1, 2, 5.5, 4, 5, 6])
    front.force = 0.0
    front.zero()
    front.force = 2.5
    assert_allclose(front.reading(), [0, 0, 2.5, 0, 0, 0])


def test_pty_carries_bytes_both_ways_through_pyserial():
    port = PtyPort()
    link = SerialTransport(port.path, 115200)
    try:
        link.open()
        payload = bytes(range(256))  # raw: no byte is translated or echoed
        port.write(payload)
        got = b""
        while len(got) < len(payload) and (chunk := link.read(1.0)):
            got += chunk
        assert got == payload
        link.write(b"\x02\x0d\x0a\x03")
        assert port.read(1.0) == b"\x02\x0d\x0a\x03"
        assert link.read(0.01) == b""
    finally:
        link.close()
        port.close()

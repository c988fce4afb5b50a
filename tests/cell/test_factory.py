"""Cell settings: validation names the field, make_cell picks the backend, env vars select it."""

from __future__ import annotations

import pickle

import pytest
from pydantic import ValidationError

from grindforce.cell.config import RsiConfig, ValiiConfig
from grindforce.cell.factory import cell_factory, make_cell, parse_cell_config
from grindforce.cell.rsi_netft import RsiNetftCell
from grindforce.cell.simulated import SimulatedCell
from grindforce.cell.valii_astek import ValiiAstekCell
from grindforce.control.spec import RunSpec

VALII = {"kind": "valii_astek", "robot": {"port": "/dev/ttyS0"}, "sensor": {"port": "/dev/ttyS1"}}


def test_make_cell_picks_each_backend():
    spec = RunSpec()
    assert isinstance(make_cell({"kind": "simulated"}, spec), SimulatedCell)
    assert isinstance(make_cell(VALII), ValiiAstekCell)
    assert isinstance(make_cell({"kind": "rsi_netft"}), RsiNetftCell)
    with pytest.raises(ValueError, match="needs the run spec"):
        make_cell({"kind": "simulated"})


def test_the_factory_is_picklable_for_the_worker_process():
    factory = pickle.loads(pickle.dumps(cell_factory(VALII)))
    cell = factory(RunSpec())
    assert isinstance(cell, ValiiAstekCell) and cell.config.robot.port == "/dev/ttyS0"


@pytest.mark.parametrize("data,where", [
    ({"kind": "fanuc"}, "kind"),
    ({**VALII, "robot": {"port": "/dev/ttyS0", "mode": "both"}}, "robot.mode"),
    ({**VALII, "sensor": {"port": "/dev/ttyS1", "filter_hz": 50}}, "sensor.filter_hz"),
    ({**VALII, "robot": {"port": "/dev/ttyS0", "request_timeout_s": 0.02}}, "request_timeout_s must exceed"),
    ({"kind": "rsi_netft", "robot": {"cycle_s": 0.005}}, "robot.cycle_s"),
    ({"kind": "rsi_netft", "robot": {"period_s": 0.0285}}, "whole number of ms"),
    ({"kind": "rsi_netft", "sensor": {"counts_per_force": 0}}, "sensor.counts_per_force"),
])
def test_bad_settings_name_the_field(data, where):
    with pytest.raises(ValidationError) as info:
        parse_cell_config(data)
    assert where in str(info.value)


def test_defaults_are_the_documented_ones():
    v = ValiiConfig(port="/dev/ttyS0")
    assert (v.baudrate, v.mode, v.period_s, v.max_late_cycles) == (115200, "cumulative", 0.028, 3)
    r = RsiConfig()
    assert (r.listen_port, r.cycle_s, r.period_s) == (49001, 0.004, 0.004)  # RSI at its own rate
    assert RsiConfig(cycle_s=0.012).period_s == 0.012 and RsiConfig(period_s=None, cycle_s=0.012).period_s == 0.012
    assert RsiConfig(period_s=0.028).period_s == 0.028  # the thesis' loop rate, spread over the cycles


@pytest.mark.parametrize("env, cycle, period", [
    ({}, 0.004, 0.004),
    ({"GRINDFORCE_CELL__ROBOT__CYCLE_S": "0.012"}, 0.012, 0.012),
    ({"GRINDFORCE_CELL__ROBOT__CYCLE_S": "0.012", "GRINDFORCE_CELL__ROBOT__PERIOD_S": "0.036"}, 0.012, 0.036),
])
def test_the_rsi_period_is_the_cycle_unless_set(monkeypatch, env, cycle, period):
    """From the environment too: the cycle's text becomes the Literal's number, the period follows the cycle."""
    monkeypatch.setenv("GRINDFORCE_CELL__KIND", "rsi_netft")
    for name, value in env.items():
        monkeypatch.setenv(name, value)
    from grindforce.settings import load_settings

    cell = load_settings().cell
    robot = cell.cell_config().robot
    assert (robot.cycle_s, robot.period_s, cell.period_s) == (cycle, period, period)


def test_an_rsi_cycle_that_is_no_number_names_the_field(monkeypatch):
    monkeypatch.setenv("GRINDFORCE_CELL__KIND", "rsi_netft")
    monkeypatch.setenv("GRINDFORCE_CELL__ROBOT__CYCLE_S", "fast")
    from grindforce.settings import load_settings

    with pytest.raises(ValidationError, match="cycle_s"):
        load_settings()


def test_environment_variables_select_and_configure_the_cell(monkeypatch):
    """The server's own settings (GRINDFORCE_CELL__...) pick and configure the cell."""
    monkeypatch.setenv("GRINDFORCE_CELL__KIND", "valii_astek")
    monkeypatch.setenv("GRINDFORCE_CELL__ROBOT__PORT", "/dev/pts/7")
    monkeypatch.setenv("GRINDFORCE_CELL__ROBOT__MODE", "non_cumulative")
    monkeypatch.setenv("GRINDFORCE_CELL__SENSOR__PORT", "/dev/pts/8")
    monkeypatch.setenv("GRINDFORCE_CELL__SENSOR__COUNTS_PER_NEWTON", "20")
    from grindforce.settings import load_settings

    cell = make_cell(load_settings().cell.cell_config())
    assert isinstance(cell, ValiiAstekCell)
    assert cell.config.robot.mode == "non_cumulative" and cell.config.sensor.counts_per_newton == 20.0
    assert cell.config.sensor.port == "/dev/pts/8"


def test_opening_a_missing_port_is_a_cell_error():
    from grindforce.cell.base import CellError

    cell = make_cell({**VALII, "robot": {"port": "/dev/does-not-exist"}})
    with pytest.raises(CellError, match="cannot open serial port /dev/does-not-exist"):
        cell.connect()

"""Issue 17: the sensor check before each pass reads the emulated Astek and Net F/T out of contact."""

from __future__ import annotations

import pytest

from .hil_harness import TOLERANT_LIMITS, Pass, thesis_like_spec
from .test_rsi_netft import OWN_RATE, SPREAD, config as rsi_config, start as rsi_start
from .test_valii_astek import config as valii_config


def check_of(p: Pass) -> dict:
    assert p.state == "COMPLETE", p.fault
    return p.record["sensor_check"]


def test_the_valii_astek_cell_is_checked_before_the_pass(emulator, spec_file):
    spec = thesis_like_spec(30)
    emu = emulator("valii", "--spec", spec_file(spec))
    p = Pass(valii_config(emu), spec, {**TOLERANT_LIMITS, "check_identified_noise": 0.2})
    emu.finish()
    check = check_of(p)
    assert check["ok"] is True and check["samples"] == 16 and check["distinct_sequences"] == 16
    assert check["tare_residual"] == pytest.approx(0.0, abs=0.1)  # the emulator's offsets, biased out
    assert check["noise_limit"] == pytest.approx(0.6)


@pytest.mark.parametrize("period", [OWN_RATE, SPREAD])
def test_the_rsi_netft_cell_is_checked_before_the_pass(emulator, spec_file, period):
    # at RSI's own rate a direct start takes the first deflection in one cycle: the profile starts at 0 N
    spec = thesis_like_spec(30, profile={"offset": 0.0}) if period is OWN_RATE else thesis_like_spec(30)
    emu, link = rsi_start(emulator, spec_file, spec, period=period)
    p = Pass(rsi_config(link, period=period), spec)
    emu.finish()
    check = check_of(p)
    assert check["ok"] is True and check["samples"] == 16 and check["distinct_sequences"] > 1
    assert check["noise_limit"] is None  # no identified noise: reported, not judged


@pytest.mark.parametrize("sign", [1, -1])
def test_the_push_test_runs_on_the_valii_astek_cell_and_catches_a_sign_error(emulator, spec_file, sign):
    """At contact the push test pushes 1 mm further: the emulated sensor's force must rise by about the model's
    stiffness; mounted the wrong way round (normal_sign -1) it falls, and the pass ends before force control."""
    spec = thesis_like_spec(30)
    emu = emulator("valii", "--spec", spec_file(spec), "--surface-offset", "1.5")
    p = Pass(valii_config(emu, sensor={"normal_sign": sign}), spec,
             {**TOLERANT_LIMITS, "contact_uncertainty": 3.0, "push_test": True})
    emu.finish()
    if sign == 1:
        assert p.state == "COMPLETE", p.fault
        push = p.record["contact"]["push_test"]
        assert push["ok"] and 0.5 < push["ratio"] < 2.0
        assert p.record["sensor_check"]["push_test"]["ok"]
    else:
        assert p.state == "FAULTED" and p.fault["cause"] == "sensor_check", p.fault
        assert "sign" in p.fault["message"] and p.record["force_control_ticks"] == 0
        assert p.record["sensor_check"]["ok"] is False and p.record["sensor_check"]["check"] == "sign"
    assert p.retracted()

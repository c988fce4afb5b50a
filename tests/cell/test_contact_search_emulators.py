"""Issue 17: the contact search and soft landing through the VAL-II and RSI drivers, against their emulators.

The emulated work lies ``--surface-offset`` mm from the nominal surface (- = higher: a direct start
meets it with the first value's deflection plus the offset). The loop's search is the one of the
simulated cell (:mod:`grindforce.loop.contact`); here the driver carries it over the real links: the
approach ends short of PSTART (VAL-II ``SearchStart``, RSI ``CMD_SEARCH`` with its ``<Standoff>``),
the robot holds the path while the loop searches and lands, and releases it when force control
starts (VAL-II ``CMD_PATH``, RSI ``CMD_PATH``).

Forces are the sensor's (hardware gives no true force): the emulated sensors read the plant's force
in whole 0.1 N (Astek) or 1e-6 N (Net F/T) without noise, so the measured peak is the contact peak.
"""

from __future__ import annotations

import numpy as np
import pytest

from grindforce.control.simulate import simulate
from grindforce.control.spec import RunSpec

from .hil_harness import TOLERANT_LIMITS, Pass, thesis_like_spec
from .test_rsi_netft import OWN_RATE, SPREAD, config as rsi_config, never_misanswered, start as rsi_start
from .test_valii_astek import config as valii_config

R0 = 10.0
SEARCH = {**TOLERANT_LIMITS, "contact_uncertainty": 5.0}


def constant_spec(ticks=40):
    spec = thesis_like_spec(ticks).model_dump(mode="json")
    spec["profile"] = {"kind": "constant", "value": R0, "ticks": ticks}
    return RunSpec.model_validate(spec)


def run_valii(emulator, spec_file, spec, offset, limits=SEARCH, mode="cumulative"):
    emu = emulator("valii", "--spec", spec_file(spec), "--surface-offset", str(offset), "--mode", mode)
    p = Pass(valii_config(emu, {"mode": mode}), spec, limits)
    return p, emu.finish()


def run_rsi(emulator, spec_file, spec, offset, limits=SEARCH, period=SPREAD):
    emu, link = rsi_start(emulator, spec_file, spec, "--surface-offset", str(offset), period=period)
    p = Pass(rsi_config(link, period=period), spec, limits)
    summary = emu.finish()
    never_misanswered(summary)
    return p, summary


def run_rsi_own_rate(emulator, spec_file, spec, offset, limits=SEARCH):
    """RSI at its own rate (the default): the search and the landing run every 4 ms cycle."""
    return run_rsi(emulator, spec_file, spec, offset, limits, period=OWN_RATE)


RUNS = {"valii": run_valii, "rsi": run_rsi, "rsi-own-rate": run_rsi_own_rate}
CYCLES_PER_TICK = {"valii": 1, "rsi": 7, "rsi-own-rate": 1}


def landing_figures(p: Pass):
    """(peak measured force before the retract, whether contact was lost after the first touch)."""
    a = p.samples
    y = a["y"][a["state"] != "DEPART"]
    touch = int(np.argmax(y >= SEARCH.get("contact_threshold", 1.0)))
    return float(np.nanmax(y)), bool(np.any(y[touch:] <= 0))


@pytest.mark.parametrize("cell", ["valii", "rsi", "rsi-own-rate"])
@pytest.mark.parametrize("offset", [-5.0, -2.0, 3.0, 5.0])
def test_the_hardware_cells_find_the_surface_and_land_softly(emulator, spec_file, cell, offset):
    spec = constant_spec()
    p, summary = RUNS[cell](emulator, spec_file, spec, offset)
    assert p.state == "COMPLETE", (p.fault, summary, p.cell.health())
    peak, lost = landing_figures(p)
    assert peak <= R0 + 2.0, peak
    assert not lost
    contact = p.record["contact"]
    assert contact["found"] and contact["surface_offset_at_contact"] == pytest.approx(offset, abs=0.6)
    assert contact["surface_offset"] == pytest.approx(offset, abs=0.6)
    assert summary["searches"] == 1 and len(summary["path_started_at"]) == 1
    # the path was held during the search and landing: the robot released it once, as force control began
    a = p.samples
    pre = a["state"] == "APPROACH"
    assert summary["path_started_at"][0] >= (np.count_nonzero(pre) - 1) * CYCLES_PER_TICK[cell]
    # from the landing on the pass is the nominal one: the surface offset is folded into the law's corrections
    # and the path starts at its first point, so the force follows simulate() of the spec (no offset, a direct
    # start on the nominal surface; the -5 % ramp leaves the law its usual small bias)
    period = p.record["period_s"]
    y, sim = p.force_control("y"), simulate(spec.at_period(period)).y
    skip = round(10 * 0.028 / period)  # the first 0.28 s
    assert np.median(np.abs(y[skip:] - sim[skip:])) <= 0.25, (y, sim)
    assert p.retracted()


@pytest.mark.parametrize("cell", ["valii", "rsi"])
def test_no_surface_within_the_range_retracts_with_a_stated_cause(emulator, spec_file, cell):
    limits = {**TOLERANT_LIMITS, "contact_uncertainty": 2.0}
    p, summary = RUNS[cell](emulator, spec_file, constant_spec(), 9.0, limits)
    assert p.state == "FAULTED" and p.fault["cause"] == "no_contact", p.fault
    assert "no contact within the search range" in p.fault["message"]
    assert p.record["force_control_ticks"] == 0 and not p.record["contact"]["found"]
    a = p.samples
    pre = a["state"] == "APPROACH"
    u = a["u"][pre]
    # from -(uncertainty + margin) to that beyond the surface plus the model's deflection at the threshold
    plan = p.record["contact"]["plan"]
    assert plan["standoff"] == 3.0 and 3.0 < plan["reach"] < 5.0
    assert np.nanmax(u) == pytest.approx(plan["reach"]) and np.nanmin(u) >= -3.0 - 1e-9
    assert np.all(a["y"][pre] < 1.0)
    assert summary["path_started_at"] == []  # the robot never left PSTART's point of the path
    assert summary["departs"] == ["command"]
    assert p.retracted()


def test_the_valii_search_works_in_non_cumulative_mode(emulator, spec_file):
    p, summary = run_valii(emulator, spec_file, constant_spec(), -3.0, mode="non_cumulative")
    assert p.state == "COMPLETE", (p.fault, summary)
    peak, lost = landing_figures(p)
    assert peak <= R0 + 2.0 and not lost


def test_the_direct_start_overshoots_a_higher_surface_on_the_valii_cell(emulator, spec_file):
    """The baseline: without the search the robot meets a 3 mm higher surface with the first value's deflection."""
    p, summary = run_valii(emulator, spec_file, constant_spec(), -3.0, TOLERANT_LIMITS)
    peak, _ = landing_figures(p)
    assert peak > R0 + 2.0
    assert summary["searches"] == 0

"""KUKA RSI + ATI Net F/T against their emulator (a separate process, UDP on loopback), through the loop's runner.

RSI at 4 ms: a 28 ms tick spans 7 RSI cycles; the responder spreads each
tick's correction over the 6 cycles before the next tick, and the emulator's
plant delay is 4 ticks = 28 cycles, so at the ticks the emulated cell is the
pure simulator's plant (RKorr carries 6 decimals of mm, Net F/T 1e6 counts/N).

Tolerance: |y - y_sim| <= 1e-3 N at every tick when no reply was late, no tick
skipped and every tick read the Net F/T record of its own RSI cycle (under load the
record can arrive after that cycle's <Rob>, or the loop can read after the next
record came, 4 ms later); otherwise (timing jitter on a loaded machine, or injected faults:
a late reply delays part of a tick's increment by a cycle) the median
|y - y_sim| <= 0.1 N, |y - y_sim| > 1 N at no more than 5 % of the ticks, and the
tracking RMS error within 0.3 N of the simulator's.
"""

from __future__ import annotations

import pytest
from .hil_harness import Pass, assert_tracks_simulation, free_udp_ports, thesis_like_spec


ROBOT = {"max_late_replies": 500, "stall_timeout_s": 0.5}
SENSOR = {"max_stale_samples": 20}
"""Settings that tolerate a loaded machine; a test of one limit sets that limit tight."""


def start(emulator, spec_file, spec, *extra):
    rsi_port, netft_port = free_udp_ports(2)
    emu = emulator("rsi", "--spec", spec_file(spec), "--console", f"127.0.0.1:{rsi_port}",
                   "--netft-port", str(netft_port), *extra)
    return emu, rsi_port, netft_port


def config(rsi_port, netft_port, robot=None, sensor=None):
    return {
        "kind": "rsi_netft",
        "robot": {"listen_host": "127.0.0.1", "listen_port": rsi_port, "start_timeout_s": 5,
                  "depart_timeout_s": 1.5, **ROBOT, **(robot or {})},
        "sensor": {"host": "127.0.0.1", "port": netft_port, **SENSOR, **(sensor or {})},
    }


def faults(*specs):
    return [a for f in specs for a in ("--fault", f)]


def clean(p: Pass) -> bool:
    """No late reply or skipped tick, and every tick read its own cycle's record (7 conversions apart)."""
    h = p.cell.health()
    ticks = p.force_control("y").size
    conversions = [s.extra["ft_sequence"] for s in p.reads[:ticks]]
    return (h.late_replies == 0 and h.detail["skipped_ticks"] == 0
            and all(b - a == 7 for a, b in zip(conversions, conversions[1:])))


def test_full_pass_tracks_the_simulator(emulator, spec_file):
    spec = thesis_like_spec(150)
    emu, rsi_port, netft_port = start(emulator, spec_file, spec)
    p = Pass(config(rsi_port, netft_port), spec)
    summary = emu.finish()
    assert p.state == "COMPLETE", (p.fault, summary, p.cell.health())
    h = p.cell.health()
    assert_tracks_simulation(p, spec, clean=clean(p), exact_atol=1e-3)
    assert p.retracted() and p.cell.in_contact() is False
    assert h.detail["ticks"] == 151  # 150 ticks and the NOALTER tick
    assert h.cycle_rate_hz > 0 and h.last_sample_age_s is not None
    assert summary["netft"]["biases"] == 1
    assert any(e["event"] == "netft_stopped" for e in emu.events)  # stop sent on close
    assert summary["departs"] == ["command"] and summary["state"] == "idle" and summary["stopped"] is None
    # the robot applied what the loop computed: the spread increments add up to the last correction
    assert summary["korr"] == pytest.approx(p.force_control("u")[-1], abs=1e-5)


def test_recoverable_faults_leave_the_pass_complete(emulator, spec_file):
    spec = thesis_like_spec(60)
    emu, rsi_port, netft_port = start(
        emulator, spec_file, spec,
        *faults("robot:late@70:2", "robot:duplicate@100:10", "robot:reorder@150", "robot:malformed@200",
                "sensor:duplicate@120:10", "sensor:reorder@170", "sensor:malformed@220"))
    p = Pass(config(rsi_port, netft_port), spec)
    summary = emu.finish()
    assert p.state == "COMPLETE", (p.fault, summary, p.cell.health())
    h = p.cell.health()
    d = h.detail
    assert h.late_replies >= 4  # 2 ignored, the held-back <Rob>, the malformed one
    assert d["rob_duplicates"] == 10 and d["rob_out_of_order"] == 1 and d["rob_bad_datagrams"] == 1
    assert d["netft_duplicates"] == 10 and d["netft_out_of_order"] == 1 and d["netft_bad_datagrams"] == 1
    assert summary["stale_replies"] <= summary["late_replies"]  # a duplicate <Rob> never got a second <Sen>
    assert_tracks_simulation(p, spec, clean=False, exact_atol=1e-3)
    assert summary["korr"] == pytest.approx(p.force_control("u")[-1], abs=1e-5)
    assert p.retracted()


@pytest.mark.parametrize("fault,message,robot,sensor", [
    # silence longer than the stall timeout, shorter than the robot's own late-reply timeout (--rsi-timeout)
    ("robot:silence@70:150", "no <Rob> for", {"stall_timeout_s": 0.2}, None),
    ("robot:late@70:20", "late replies in this pass", {"max_late_replies": 10}, None),
    ("sensor:stop@70:0", "Net F/T: no new record", None, {"max_stale_samples": 2}),
    ("sensor:status@70", "Net F/T status 0x80020000", None, None),
])
def test_a_fault_trips_and_retracts(emulator, spec_file, fault, message, robot, sensor):
    spec = thesis_like_spec(40)
    emu, rsi_port, netft_port = start(emulator, spec_file, spec, "--fault", fault, "--rsi-timeout", "1000")
    p = Pass(config(rsi_port, netft_port, robot, sensor), spec)
    summary = emu.finish()
    assert p.state == "FAULTED"
    assert p.fault["cause"] == "cell_error" and message in p.fault["message"]
    assert 10 <= p.fault["tick"] < 40, p.fault
    assert p.retracted() and p.cell.in_contact() is False, (p.fault, p.record["retract"], summary)
    assert summary["departs"] == ["command"] and summary["state"] == "idle" and summary["stopped"] is None


def test_rsi_stopped_by_the_robot_is_a_fault_without_a_confirmed_retract(emulator, spec_file):
    """The robot's own late-reply timeout comes first: RSI stops and the robot goes silent."""
    spec = thesis_like_spec(40)
    emu, rsi_port, netft_port = start(emulator, spec_file, spec, "--rsi-timeout", "3",
                                      "--fault", "robot:late@70:0")
    p = Pass(config(rsi_port, netft_port, robot={"max_late_replies": 50, "stall_timeout_s": 0.2}), spec)
    summary = emu.finish()
    assert p.state == "FAULTED" and "no <Rob> for" in p.fault["message"]
    assert not p.retracted() and "retract not confirmed" in p.record["retract"]["depart_error"]
    assert p.cell.in_contact() is None
    assert summary["stopped"].startswith("4 late replies in a row")


@pytest.mark.parametrize("robot,message", [
    ({"upper_limit_mm": 3.0}, "outside the link's limits"),
    ({"max_cycle_step_mm": 0.2}, "above max_cycle_step_mm"),
])
def test_corrections_beyond_the_limits_are_refused(emulator, spec_file, robot, message):
    spec = thesis_like_spec(40)
    emu, rsi_port, netft_port = start(emulator, spec_file, spec)
    p = Pass(config(rsi_port, netft_port, robot=robot), spec)
    summary = emu.finish()
    assert p.state == "FAULTED" and message in p.fault["message"] and "refused" in p.fault["message"]
    assert p.retracted()
    assert abs(summary["korr"]) <= robot.get("upper_limit_mm", 1e9)  # nothing beyond the limit reached the robot


def test_two_passes_on_one_robot(emulator, spec_file):
    spec = thesis_like_spec(25)
    emu, rsi_port, netft_port = start(emulator, spec_file, spec)
    first = Pass(config(rsi_port, netft_port), spec)
    second = Pass(config(rsi_port, netft_port), spec)
    summary = emu.finish()
    assert first.state == second.state == "COMPLETE", (first.fault, second.fault)
    assert summary["passes"] == 2 and summary["netft"]["biases"] == 2


def test_a_12_ms_rsi_cycle_tracks_the_simulator(emulator, spec_file):
    """Ticks 2 or 3 RSI cycles apart (IPOC >= IPOC_0 + 28 k); the plant's 0.112 s delay is 9.33 cycles."""
    spec = thesis_like_spec(60)
    emu, rsi_port, netft_port = start(emulator, spec_file, spec, "--cycle", "0.012")
    p = Pass(config(rsi_port, netft_port, robot={"cycle_s": 0.012}), spec)
    summary = emu.finish()
    assert p.state == "COMPLETE", (p.fault, summary, p.cell.health())
    # the cell differs from the tick-sampled plant (a tick falls up to 8 ms after its grid time): never exact
    assert_tracks_simulation(p, spec, clean=False, exact_atol=0.0)
    assert summary["korr"] == pytest.approx(p.force_control("u")[-1], abs=1e-5)

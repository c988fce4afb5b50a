"""KUKA RSI + ATI Net F/T against their emulator (a separate process, UDP on loopback), through the loop's runner.

The console's and the emulator's default is RSI at its own rate (a tick every RSI cycle:
test_rsi_at_its_own_rate_...). Most passes here name the thesis' 28 ms loop (``SPREAD``: the
helpers :func:`start` and :func:`config` pass it unless a test gives a period), which the
responder must keep doing right, and whose timing the tolerances below are derived for.

RSI at 4 ms with a 28 ms loop: a 28 ms tick spans 7 RSI cycles; the responder spreads each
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

import numpy as np
import pytest

from grindforce.control.simulate import simulate

from .hil_harness import TOLERANT_LIMITS, Pass, assert_tracks_simulation, free_udp_ports, thesis_like_spec


ROBOT = {"max_late_in_row": 50, "max_late_in_window": 900, "stall_timeout_s": 0.5}
SENSOR = {"max_stale_samples": 20, "decimation": "newest"}
"""Settings that tolerate a loaded machine; a test of one limit sets that limit tight."""


class Link:
    """The emulator's endpoints: the console's RSI port, the Net F/T port, the robot's source port."""

    def __init__(self, emu, rsi_port, netft_port):
        self.rsi_port, self.netft_port = rsi_port, netft_port
        self.robot_port = emu.ready["rsi_source_port"]


SPREAD = 0.028
"""The loop's tick unless a test gives one: the thesis' 28 ms, each tick's correction spread over its RSI cycles."""

OWN_RATE = None
"""``period=OWN_RATE``: give the emulator and the cell no period at all, their default (a tick every RSI cycle)."""


def start(emulator, spec_file, spec, *extra, period=SPREAD):
    rsi_port, netft_port = free_udp_ports(2)
    if period is not None and "--period" not in extra:
        extra = (*extra, "--period", str(period))
    emu = emulator("rsi", "--spec", spec_file(spec), "--console", f"127.0.0.1:{rsi_port}",
                   "--netft-port", str(netft_port), *extra)
    return emu, Link(emu, rsi_port, netft_port)


def config(link, robot=None, sensor=None, tolerant=True, period=SPREAD):
    """The cell's settings: the emulator's addresses (robot_port: its source port), loose limits if ``tolerant``,
    the loop's tick ``period`` (None: the default, RSI at its own rate) unless ``robot`` names one."""
    return {
        "kind": "rsi_netft",
        "robot": {"listen_host": "127.0.0.1", "listen_port": link.rsi_port, "robot_host": "127.0.0.1",
                  "robot_port": link.robot_port, "start_timeout_s": 5, "depart_timeout_s": 1.5,
                  **({} if period is None else {"period_s": period}),
                  **(ROBOT if tolerant else {}), **(robot or {})},
        "sensor": {"host": "127.0.0.1", "port": link.netft_port, **(SENSOR if tolerant else {}), **(sensor or {})},
    }


def never_misanswered(summary):
    """What the link guarantees whatever the timing: no <Rob> answered twice, no IPOC answered that was not sent."""
    assert summary["double_replies"] == 0 and summary["foreign_replies"] == 0, summary
    assert summary["forged_answered"] == 0, summary


def faults(*specs):
    return [a for f in specs for a in ("--fault", f)]


def clean(p: Pass) -> bool:
    """No late reply or skipped tick, and every tick read its own cycle's record (7 conversions apart)."""
    h = p.cell.health()
    ticks = p.force_control("y").size
    conversions = [s.extra["ft_sequence"] for s in p.reads[:ticks]]
    return (h.late_replies == 0 and h.detail["skipped_ticks"] == 0
            and all(b - a == 7 for a, b in zip(conversions, conversions[1:], strict=False)))


def test_full_pass_tracks_the_simulator(emulator, spec_file):
    spec = thesis_like_spec(150)
    emu, link = start(emulator, spec_file, spec)
    p = Pass(config(link), spec)
    summary = emu.finish()
    assert p.state == "COMPLETE", (p.fault, summary, p.cell.health())
    h = p.cell.health()
    never_misanswered(summary)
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
    emu, link = start(
        emulator, spec_file, spec,
        *faults("robot:late@70:2", "robot:duplicate@100:10", "robot:reorder@150", "robot:malformed@200",
                "sensor:duplicate@120:10", "sensor:reorder@170", "sensor:malformed@220"))
    p = Pass(config(link), spec)
    summary = emu.finish()
    assert p.state == "COMPLETE", (p.fault, summary, p.cell.health())
    h = p.cell.health()
    d = h.detail
    assert h.late_replies >= 4  # 2 ignored, the held-back <Rob>, the malformed one
    assert d["rob_duplicates"] == 10 and d["rob_out_of_order"] == 1 and d["rob_bad_datagrams"] == 1
    assert d["netft_duplicates"] == 10 and d["netft_out_of_order"] == 1 and d["netft_bad_datagrams"] == 1
    # the link's guarantee, not a race: a duplicate <Rob> never got a second <Sen>, nor the held-back one any
    never_misanswered(summary)
    assert_tracks_simulation(p, spec, clean=False, exact_atol=1e-3)
    assert summary["korr"] == pytest.approx(p.force_control("u")[-1], abs=1e-5)
    assert p.retracted()


@pytest.mark.parametrize("fault,message,robot,sensor", [
    # silence longer than the stall timeout, shorter than the robot's own late-reply timeout (--rsi-timeout)
    ("robot:silence@70:150", "no <Rob> for", {"stall_timeout_s": 0.2}, None),
    ("robot:late@70:20", "late replies in this pass", {"max_late_replies": 10}, None),
    ("robot:late@70:20", "late replies in a row", {"max_late_in_row": 8}, None),
    ("robot:late@70:30", "late replies within the last 100 cycles",
     {"max_late_in_window": 12, "late_window_cycles": 100}, None),
    ("sensor:stop@70:0", "Net F/T: no new record", None, {"max_stale_samples": 2}),
    ("sensor:status@70", "Net F/T status 0x80020000", None, None),
])
def test_a_fault_trips_and_retracts(emulator, spec_file, fault, message, robot, sensor):
    spec = thesis_like_spec(40)
    emu, link = start(emulator, spec_file, spec, "--fault", fault, "--rsi-timeout", "1000")
    p = Pass(config(link, {"robot_timeout_cycles": 1000, **(robot or {})}, sensor), spec)
    summary = emu.finish()
    assert p.state == "FAULTED"
    assert p.fault["cause"] == "cell_error" and message in p.fault["message"], p.fault
    # injected at the robot's tick 10: the loop's tick index lags the robot's by the ticks it skipped
    assert p.fault["tick"] + p.cell.health().detail["skipped_ticks"] >= 10 and p.fault["tick"] < 40, (p.fault, p.cell.health())
    assert p.retracted() and p.cell.in_contact() is False, (p.fault, p.record["retract"], summary)
    assert summary["departs"] == ["command"] and summary["state"] == "idle" and summary["stopped"] is None
    never_misanswered(summary)


@pytest.mark.parametrize("fault", ["robot:late@70:0", "robot:silence@70:0"])
def test_rsi_stopped_by_the_robot_ends_with_a_stated_bounded_reason(emulator, spec_file, fault):
    """The robot's own timeout comes first (it is 3 here, the console believes 20): RSI stops and the robot
    goes silent; the retract is given up once the robot has been silent for its timeout, with that reason."""
    spec = thesis_like_spec(40)
    emu, link = start(emulator, spec_file, spec, "--rsi-timeout", "3", "--fault", fault)
    p = Pass(config(link, robot={"stall_timeout_s": 0.2, "robot_timeout_cycles": 20, "max_late_in_row": 10,
                                 "depart_timeout_s": 30}),
             spec)
    summary = emu.finish()
    assert p.state == "FAULTED" and "no <Rob> for" in p.fault["message"], p.fault
    error = p.record["retract"]["depart_error"]
    assert not p.retracted() and "robot silent: retract unconfirmed after" in error, error
    assert p.cell.in_contact() is None
    assert summary["stopped"].startswith("4 late replies in a row")


def test_the_console_trips_before_the_robot_stops_rsi_and_the_retract_is_confirmed(emulator, spec_file):
    """Default limits against a robot whose RSI timeout is the configured one: the console trips first."""
    spec = thesis_like_spec(40)
    emu, link = start(emulator, spec_file, spec, "--rsi-timeout", "100", "--fault", "robot:late@70:40")
    p = Pass(config(link, tolerant=False), spec, limits=TOLERANT_LIMITS)
    summary = emu.finish()
    assert p.state == "FAULTED" and "late replies in a row (allowed 25" in p.fault["message"], p.fault
    assert p.retracted() and p.cell.in_contact() is False, (p.record["retract"], summary)
    assert summary["stopped"] is None and summary["departs"] == ["command"]


@pytest.mark.parametrize("robot_port", ["configured", "latched"])
def test_forged_datagrams_and_ipoc_jumps_are_never_answered(emulator, spec_file, robot_port):
    """A <Rob> from another local socket (the cycle's IPOC, the depart state) and <Rob>s with the IPOC 10**6 ms
    ahead from the robot's own socket: counted, ignored, never answered; the pass goes on undisturbed."""
    spec = thesis_like_spec(60)
    forged = [f"robot:forge@{c}" for c in (30, 90, 200, 300)]
    jumps = [f"robot:jump@{c}" for c in (60, 150, 250)]
    emu, link = start(emulator, spec_file, spec, *faults(*forged, *jumps))
    robot = {"robot_port": None} if robot_port == "latched" else {}
    p = Pass(config(link, robot=robot, tolerant=False), spec, limits=TOLERANT_LIMITS)
    summary = emu.finish()
    assert p.state == "COMPLETE", (p.fault, summary, p.cell.health())
    d = p.cell.health().detail
    assert summary["forged_sent"] == 4 and summary["jumps_sent"] == 3
    assert d["rob_strangers"] == 4
    # every jump is counted, and nothing else (17-22 were counted in CI while a garbage collection of the large test
    # process stalled the responder after the links had started: the runner now collects before they start)
    assert d["rob_ipoc_jumps"] == 3, d["rob_last_jumps"]
    never_misanswered(summary)
    assert_tracks_simulation(p, spec, clean=False, exact_atol=1e-3)
    assert p.retracted()


def test_healthy_passes_do_not_trip_with_the_default_settings(emulator, spec_file):
    """Three fault-free passes in a row with the product's RSI and Net F/T settings: all COMPLETE (0 trips).

    The loop's own overrun limits are relaxed (the loop thread here is the test's, at normal
    priority on a shared machine; the worker would run it real time). The long version
    (10 x 60 s with the product's safety limits, the late replies counted) is bench/hardware_links.py.
    """
    spec = thesis_like_spec(250)
    emu, link = start(emulator, spec_file, spec)
    passes = [Pass(config(link, tolerant=False), spec, limits=TOLERANT_LIMITS) for _ in range(3)]
    summary = emu.finish()
    assert [p.state for p in passes] == ["COMPLETE"] * 3, [(p.fault, p.cell.health()) for p in passes]
    assert all(p.retracted() for p in passes)
    assert summary["passes"] == 3
    never_misanswered(summary)


@pytest.mark.parametrize("robot,message", [
    ({"upper_limit_mm": 3.0}, "outside the link's limits"),
    ({"max_cycle_step_mm": 0.2}, "above max_cycle_step_mm"),
])
def test_corrections_beyond_the_limits_are_refused(emulator, spec_file, robot, message):
    spec = thesis_like_spec(40)
    emu, link = start(emulator, spec_file, spec)
    p = Pass(config(link, robot=robot), spec)
    summary = emu.finish()
    assert p.state == "FAULTED" and message in p.fault["message"] and "refused" in p.fault["message"]
    assert p.retracted()
    assert abs(summary["korr"]) <= robot.get("upper_limit_mm", 1e9)  # nothing beyond the limit reached the robot


def test_the_product_decimates_each_ticks_records_to_their_mean(emulator, spec_file):
    """The product's Net F/T setting (decimation: mean): each 28 ms tick's sample is the mean of the 7 records the
    sensor streamed during it (one per 4 ms RSI cycle); the pass completes and tracks the simulator within the
    loaded-machine tolerance (the mean lags the tick's own record by half a tick)."""
    spec = thesis_like_spec(150)
    emu, link = start(emulator, spec_file, spec)
    p = Pass(config(link, sensor={"decimation": "mean"}), spec)
    summary = emu.finish()
    assert p.state == "COMPLETE", (p.fault, summary, p.cell.health())
    d = p.cell.health().detail
    assert d["netft_decimation"] == "mean"
    per_tick = [s.extra["records"] for s in p.reads[1:p.force_control("y").size]]
    assert np.median(per_tick) == 7 and sum(per_tick) <= d["netft_records"]
    never_misanswered(summary)
    assert_tracks_simulation(p, spec, clean=False, exact_atol=1e-3)


def test_two_passes_on_one_robot(emulator, spec_file):
    spec = thesis_like_spec(25)
    emu, link = start(emulator, spec_file, spec)
    first = Pass(config(link), spec)
    second = Pass(config(link), spec)
    summary = emu.finish()
    assert first.state == second.state == "COMPLETE", (first.fault, second.fault)
    assert summary["passes"] == 2 and summary["netft"]["biases"] == 2


def test_a_12_ms_rsi_cycle_tracks_the_simulator(emulator, spec_file):
    """Ticks 2 or 3 RSI cycles apart (IPOC >= IPOC_0 + 28 k); the plant's 0.112 s delay is 9.33 cycles."""
    spec = thesis_like_spec(60)
    emu, link = start(emulator, spec_file, spec, "--cycle", "0.012")
    p = Pass(config(link, robot={"cycle_s": 0.012}), spec)
    summary = emu.finish()
    assert p.state == "COMPLETE", (p.fault, summary, p.cell.health())
    # the cell differs from the tick-sampled plant (a tick falls up to 8 ms after its grid time): never exact
    assert_tracks_simulation(p, spec, clean=False, exact_atol=0.0)
    assert summary["korr"] == pytest.approx(p.force_control("u")[-1], abs=1e-5)


@pytest.mark.parametrize("cycle, named", [(0.004, False), (0.012, False), (0.004, True)])
def test_rsi_at_its_own_rate_the_law_runs_every_cycle_and_passes_complete(emulator, spec_file, cycle, named):
    """The default (no period given; or period_s = cycle_s named): every RSI cycle is a tick of the law (nothing
    spread); the emulator's robot has its 4 cycles of delay; the pass completes with no trip and tracks simulate
    at the cycle's period."""
    spec = thesis_like_spec(150, profile={"offset": 0.0})  # 4.2 s from 0 N: no first step beyond a cycle's limit
    period = cycle if named else OWN_RATE
    emu, link = start(emulator, spec_file, spec, "--cycle", str(cycle), period=period)
    p = Pass(config(link, robot={"cycle_s": cycle}, period=period), spec)
    summary = emu.finish()
    assert p.state == "COMPLETE" and p.fault is None, (p.fault, summary, p.cell.health())
    never_misanswered(summary)
    assert p.record["period_s"] == cycle
    sim = simulate(spec.at_period(cycle))
    y = p.force_control("y")
    assert y.size == sim.y.size == round(150 * 0.028 / cycle)
    diff = np.abs(y - sim.y)
    info = f"max {diff.max():.3g} N at tick {int(diff.argmax())}, health {p.cell.health()}"
    assert np.median(diff) <= 0.1 and np.mean(diff > 1.0) <= 0.05, info
    assert abs(p.record["metrics"]["rms_error"] - sim.metrics["rms_error"]) <= 0.3, info
    assert p.cell.health().detail["ticks"] == y.size + 1  # every cycle a tick, and the NOALTER tick
    assert summary["korr"] == pytest.approx(p.force_control("u")[-1], abs=1e-5)  # each reply: the whole step
    assert p.retracted() and p.cell.in_contact() is False


def test_at_its_own_rate_a_direct_start_beyond_a_cycles_step_is_refused_before_the_robot_moves(emulator, spec_file):
    """The thesis' direct start from 5 N: the law's first command is the whole initial deflection (about 4 mm), which
    at RSI's own rate would go in one 4 ms cycle (1 m/s). It is refused, the message says what to do instead, the
    robot never moved and retracts; the same pass with a contact search lands softly (test_contact_search_...)."""
    spec = thesis_like_spec(30)
    emu, link = start(emulator, spec_file, spec, period=OWN_RATE)
    p = Pass(config(link, period=OWN_RATE), spec)
    summary = emu.finish()
    never_misanswered(summary)
    assert p.state == "FAULTED" and p.fault["tick"] == 0, p.fault
    assert "above max_cycle_step_mm = 2.5: refused" in p.fault["message"]
    assert "limits.contact_uncertainty" in p.fault["message"] and "robot.period_s" in p.fault["message"]
    assert summary["korr"] == 0.0  # no correction ever reached the robot
    assert p.retracted()

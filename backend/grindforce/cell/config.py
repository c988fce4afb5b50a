"""Validated settings of every cell backend; ``kind`` picks the backend (see :func:`~grindforce.cell.factory.make_cell`).

These are server settings (``GRINDFORCE_CELL__KIND=valii_astek``,
``GRINDFORCE_CELL__ROBOT__PORT=/dev/ttyS0``, ...; see README). Units are in the
field descriptions: s, mm, N, counts.
"""

from __future__ import annotations

from typing import Annotated, Literal, Union, get_args

from pydantic import BaseModel, ConfigDict, Field, model_validator

from ..control import units
from . import astek_framer, netft_framer, rsi_framer, valii_framer
from .simulated import SimulatedCellOptions

Axis = Literal["fx", "fy", "fz"]
AXIS_INDEX = {"fx": 0, "fy": 1, "fz": 2}


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid")


class _ForceAxis(_Model):
    normal_axis: Axis = Field("fz", description="the sensor axis along tool z")
    normal_sign: Literal[1, -1] = Field(1, description="+1 if a push on the work reads positive on that axis")
    max_stale_samples: int = Field(
        2, ge=0, le=100, description="consecutive ticks without a new sample before the cell raises CellError"
    )


class _CorrectionLimits(_Model):
    lower_limit_mm: float = Field(-25.0, ge=-1000, le=0, description="smallest total correction, mm (refused below)")
    upper_limit_mm: float = Field(25.0, ge=0, le=1000, description="largest total correction, mm (refused above)")


class ValiiConfig(_CorrectionLimits):
    """The VAL-II ALTER serial link (the robot paces the loop)."""

    port: str = Field(..., min_length=1, description="serial device, e.g. /dev/ttyS0 or an emulator's /dev/pts/N")
    baudrate: int = Field(valii_framer.BAUDRATE, gt=0, le=4_000_000, description="baud, 8N1")
    mode: Literal["cumulative", "non_cumulative"] = Field(
        "cumulative", description="ALTER mode of the robot's program: increments, or offsets from the nominal path"
    )
    period_s: float = Field(units.SAMPLE_PERIOD, gt=0, le=1, description="ALTER cycle, s (28 ms)")
    request_timeout_s: float = Field(0.1, gt=0, le=10, description="no ALTER request for this long: link down, s")
    max_late_cycles: int = Field(3, ge=0, le=10_000, description="late cycles in a pass before the cell raises")
    start_timeout_s: float = Field(30.0, gt=0, le=600, description="approach to PSTART, s")
    depart_timeout_s: float = Field(30.0, gt=0, le=600, description="DEPARTS, s")

    @model_validator(mode="after")
    def _timeout_after_period(self):
        if self.request_timeout_s <= self.period_s:
            raise ValueError(f"request_timeout_s must exceed period_s ({self.period_s} s)")
        return self


class AstekConfig(_ForceAxis):
    """The Astek FS6 sensor's serial link (polled once per tick)."""

    port: str = Field(..., min_length=1, description="serial device")
    baudrate: int = Field(astek_framer.BAUDRATE, gt=0, le=4_000_000, description="baud, 8N1")
    counts_per_newton: float = Field(astek_framer.COUNTS_PER_NEWTON, gt=0, le=1e9, description="force scale")
    counts_per_newton_metre: float = Field(astek_framer.COUNTS_PER_NEWTON_METRE, gt=0, le=1e9,
                                           description="moment scale")
    filter_hz: Literal[15, 30, 60, 120, 240] = Field(60, description="the sensor's digital low-pass cutoff, Hz")
    sample_timeout_s: float = Field(0.01, gt=0, le=1, description="wait for the answer to a query, s")
    command_timeout_s: float = Field(0.5, gt=0, le=10, description="wait for bias and filter acknowledgements, s")


class RsiConfig(_CorrectionLimits):
    """The KUKA RSI Ethernet link (the robot sends, the console answers every cycle)."""

    listen_host: str = Field(
        "127.0.0.1", min_length=1,
        description="local address the responder binds to: the console's address on the robot's network "
                    "(the IP the RSI ETHERNET object sends to), never 0.0.0.0 on a shared network")
    listen_port: int = Field(rsi_framer.DEFAULT_PORT, ge=0, le=65535, description="UDP port (0 = any, for tests)")
    robot_host: str = Field(
        "127.0.0.1", min_length=1,
        description="the robot controller's RSI address: datagrams from any other address are counted and ignored")
    robot_port: int | None = Field(
        None, ge=1, le=65535,
        description="the robot's UDP source port; None: the port of the first <Rob> from robot_host is kept for "
                    "the RSI session (a KRC sends from an ephemeral port), others are counted and ignored")
    robot_timeout_cycles: int = Field(
        100, ge=1, le=100_000,
        description="the ETHERNET object's timeout: late replies in a row after which the robot stops RSI; the "
                    "retract is given up as unconfirmable after the robot has been silent this many cycles")
    cycle_s: Literal[0.004, 0.012] = Field(0.004, description="RSI cycle, s")
    period_s: float = Field(
        0.004, gt=0, le=1,
        description="force-loop tick, s; left out: cycle_s, RSI at its own rate (the law runs every RSI cycle, each "
                    "reply the whole step); longer (28 ms, VAL-II's tick): each tick's correction is spread over its "
                    "RSI cycles")
    max_cycle_step_mm: float = Field(2.5, gt=0, le=100, description="largest correction in one RSI cycle, mm")
    max_late_in_row: int = Field(
        25, ge=0, le=100_000,
        description="late replies in a row before the cell raises (RSI's own criterion; below "
                    "robot_timeout_cycles, so that the console trips while the robot still listens for the retract)")
    max_late_in_window: int = Field(
        50, ge=0, le=100_000,
        description="late replies within the last late_window_cycles RSI cycles before the cell raises "
                    "(RSI's late-percentage criterion: by default 5 %)")
    late_window_cycles: int = Field(1000, ge=1, le=1_000_000, description="the window of max_late_in_window, cycles")
    max_late_replies: int | None = Field(
        None, ge=0, le=1_000_000, description="late replies in a whole pass before the cell raises (None: no limit)")
    stall_timeout_s: float = Field(0.05, gt=0, le=10, description="no <Rob> for this long: link down, s")
    start_timeout_s: float = Field(30.0, gt=0, le=600, description="approach to PSTART, s")
    depart_timeout_s: float = Field(30.0, gt=0, le=600, description="retract, s")
    responder_priority: int | None = Field(
        20, ge=1, le=99,
        description="SCHED_FIFO priority of the responder thread, which must answer within every 4 ms cycle "
                    "whatever else the host runs (applied if the OS allows: root or CAP_SYS_NICE; health "
                    "detail 'responder_scheduler' says what applied); None: normal scheduling")
    gil_switch_interval_s: float | None = Field(
        0.0005, gt=0, le=0.1,
        description="while connected, sys.setswitchinterval: how long another Python thread may hold the "
                    "interpreter before the responder gets it (Python's default 5 ms exceeds a 4 ms RSI cycle); "
                    "None leaves it alone",
    )

    @model_validator(mode="before")
    @classmethod
    def _own_rate_by_default(cls, data):
        """The period belongs to the cell: without a period_s (or with None) the loop ticks every RSI cycle.

        cycle_s from the environment (``GRINDFORCE_CELL__ROBOT__CYCLE_S=0.012``) is text; a Literal of floats
        takes no text, so it becomes a number here (text that is no number is left for the field to refuse).
        """
        if not isinstance(data, dict):
            return data
        data = dict(data)
        if isinstance(data.get("cycle_s"), str):
            try:
                data["cycle_s"] = float(data["cycle_s"])
            except ValueError:
                pass
        if data.get("period_s") is None:
            data["period_s"] = data.get("cycle_s", cls.model_fields["cycle_s"].default)
        return data

    @model_validator(mode="after")
    def _whole_ms(self):
        for name in ("period_s", "cycle_s"):
            ms = getattr(self, name) * 1000
            if abs(ms - round(ms)) > 1e-9:
                raise ValueError(f"{name} must be a whole number of ms (IPOC counts ms)")
        if self.period_s < self.cycle_s:
            raise ValueError("period_s must be at least one RSI cycle")
        if self.max_late_in_row >= self.robot_timeout_cycles:
            raise ValueError("max_late_in_row must be below robot_timeout_cycles (the console trips first)")
        return self


class NetFTConfig(_ForceAxis):
    """The ATI Net F/T sensor (RDT over UDP, streaming)."""

    host: str = Field("192.168.1.1", description="the sensor's address")
    port: int = Field(netft_framer.DEFAULT_PORT, ge=1, le=65535, description="RDT UDP port")
    counts_per_force: float = Field(netft_framer.COUNTS_PER_FORCE, gt=0, le=1e12, description="counts per N")
    counts_per_torque: float = Field(netft_framer.COUNTS_PER_TORQUE, gt=0, le=1e12, description="counts per N m")
    sample_timeout_s: float = Field(0.002, ge=0, le=1, description="wait for a record when none is queued at a tick, s")
    bias_timeout_s: float = Field(0.5, gt=0, le=10, description="wait for a record after the bias command, s")
    decimation: Literal["mean", "newest"] = Field(
        "mean", description="how the records streamed since the last tick become its one sample: mean (a boxcar over "
                            "the tick, the decimation filter: no aliasing of the disk's vibration near multiples of "
                            "the loop's rate, noise down by the root of the records per tick, half a tick of lag) or "
                            "newest (the last record alone)")


class SimulatedCellConfig(_Model):
    """The core's simulated plant (the run spec's plant and disturbance), paced by the worker's clock."""

    kind: Literal["simulated"] = "simulated"
    options: SimulatedCellOptions = Field(default_factory=SimulatedCellOptions)


class ValiiAstekCellConfig(_Model):
    """A PUMA 560 under VAL-II (ALTER) with an Astek FS6 sensor: the thesis' cell."""

    kind: Literal["valii_astek"] = "valii_astek"
    robot: ValiiConfig
    sensor: AstekConfig


class RsiNetftCellConfig(_Model):
    """A KUKA arm with RSI and an ATI Net F/T sensor."""

    kind: Literal["rsi_netft"] = "rsi_netft"
    robot: RsiConfig = Field(default_factory=RsiConfig)
    sensor: NetFTConfig = Field(default_factory=NetFTConfig)


CellConfig = Annotated[
    Union[SimulatedCellConfig, ValiiAstekCellConfig, RsiNetftCellConfig], Field(discriminator="kind")
]

CELL_KINDS: tuple[str, ...] = tuple(cls.model_fields["kind"].default for cls in get_args(get_args(CellConfig)[0]))
"""Every cell kind, from the :data:`CellConfig` union (the settings' ``cell.kind``)."""

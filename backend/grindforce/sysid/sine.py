"""Single-frequency response by the Fourier series of section 3.3.1 (eq. 2-9).

For a record holding a whole number m of cycles of the input, the Fourier
coefficients at m (eq. 4 and 9)::

    A_m = (2/N) R_DFT(m)       B_m = (2/N) I_DFT(m)       DFT(m) = R_DFT(m) - j I_DFT(m)

give the input's and the output's sinusoidal components at the excitation
frequency; their ratio is the response there. Only that component of the output
is used, so the estimate holds for a nonlinear plant too (harmonics it creates
fall in other bins). An output measured in g is turned into displacement with
the factor of step 5 (-(2/N) / omega_m^2 with the unit conversion), see
:func:`grindforce.sysid.spectra.displacement_factor`.

Phases are in degrees, (-180, 180]; a single frequency cannot tell a lag of
-40 from -400 degrees, so :meth:`SineResponse.phase_near` picks the branch next
to a reference (the random-input estimate, or a delay model).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..control import units
from . import _checks
from ._checks import SysidError
from .spectra import Sensor, displacement_factor

MIN_POWER_FRACTION = 0.9
"""Share of the input's varying power that must sit in one bin for the record to count as a sine test."""


def fourier_coefficients(x, m: int) -> tuple[float, float, float]:
    """(A_0, A_m, B_m) of the Fourier series of a record x (eq. 4, 9)."""
    x = _checks.signal("x", x)
    n = x.size
    if not 0 < m < n / 2:
        raise SysidError(f"m: must be between 1 and {(n - 1) // 2} for {n} samples, got {m}")
    dft = np.fft.rfft(x)
    r_dft, i_dft = dft[m].real, -dft[m].imag
    return float(dft[0].real / n), float(2.0 / n * r_dft), float(2.0 / n * i_dft)


@dataclass
class SineResponse:
    """Response at one excitation frequency.

    Attributes:
        frequency: omega_m / 2 pi, Hz.
        cycles: m, whole cycles of the input in the record.
        samples: N.
        magnitude: |Z_m| / |U_m| (units of z per unit of u).
        phase_deg: Phase of the output's component relative to the input's, (-180, 180].
        input_amplitude, output_amplitude: sqrt(A_m^2 + B_m^2) of u and z (z after any
            acceleration to displacement conversion).
        power_fraction: Share of the input's varying power at bin m.
        phase_unwrapped_deg: The phase on the branch chosen by :meth:`phase_near`
            (equal to ``phase_deg`` until then).
    """

    frequency: float
    cycles: int
    samples: int
    magnitude: float
    phase_deg: float
    input_amplitude: float
    output_amplitude: float
    power_fraction: float
    phase_unwrapped_deg: float | None = None

    def __post_init__(self):
        if self.phase_unwrapped_deg is None:
            self.phase_unwrapped_deg = self.phase_deg

    @property
    def h(self) -> complex:
        return self.magnitude * np.exp(1j * np.radians(self.phase_deg))

    def phase_near(self, reference_deg: float) -> float:
        """The phase plus the multiple of 360 degrees closest to ``reference_deg``; stored in phase_unwrapped_deg."""
        self.phase_unwrapped_deg = float(self.phase_deg + 360.0 * np.round((reference_deg - self.phase_deg) / 360.0))
        return self.phase_unwrapped_deg

    def to_dict(self) -> dict:
        return _checks.jsonable(dict(self.__dict__))


def sine_response(
    u,
    z,
    *,
    period: float = units.SAMPLE_PERIOD,
    samples_per_cycle: int | None = None,
    acceleration: Sensor | None = None,
    mm_per_unit: float = 1.0,
) -> SineResponse:
    """The response at the input's frequency from one sine-test record (eq. 2-9).

    Args:
        u: Commanded displacement, shape (N,), a sinusoid with a whole number of cycles.
        z: Measured output, shape (N,): displacement, force, or acceleration in g
            if ``acceleration`` names the sensor (then converted to displacement in
            the units of u, ``mm_per_unit`` mm each).
        period: T, s.
        samples_per_cycle: The input's period in samples; N must be a multiple of it.
            Default: found from the largest component of u's spectrum.

    Raises:
        SysidError: bad data, or an input that is not a whole-cycle sinusoid.
    """
    u, z = _checks.pair(u, z, min_length=4)
    period = _checks.period(period)
    _checks.not_constant("u", u)
    n = u.size
    du = np.fft.rfft(u - u.mean())
    power = np.abs(du) ** 2
    if samples_per_cycle is not None:
        if samples_per_cycle <= 2 or n % samples_per_cycle:
            raise SysidError(
                f"samples_per_cycle: {samples_per_cycle} must be > 2 and divide the {n} samples (whole cycles)"
            )
        m = n // samples_per_cycle
    else:
        m = int(np.argmax(power[1:(n - 1) // 2 + 1])) + 1
    fraction = float(power[m] / power[1:].sum())
    if fraction < MIN_POWER_FRACTION:
        raise SysidError(
            f"u: not a sinusoid with a whole number of cycles in the record (only {100 * fraction:.0f} % of its power "
            f"at {m} cycles); trim the record to whole cycles"
        )
    _, au, bu = fourier_coefficients(u, m)
    _, az, bz = fourier_coefficients(z - z.mean(), m)
    # DFT(m) = R - jI = (N/2)(A_m - j B_m): work with the complex coefficients A_m - j B_m
    cu, cz = complex(au, -bu), complex(az, -bz)
    freq = m / (n * period)
    if acceleration is not None:
        cz *= float(displacement_factor(freq, sensor=acceleration, period=period, mm_per_unit=mm_per_unit))
    h = cz / cu
    phase = float(np.degrees(np.angle(h)))
    if phase <= -180.0:
        phase += 360.0
    return SineResponse(
        frequency=float(freq), cycles=m, samples=n, magnitude=float(abs(h)), phase_deg=phase,
        input_amplitude=float(abs(cu)), output_amplitude=float(abs(cz)), power_fraction=fraction,
    )

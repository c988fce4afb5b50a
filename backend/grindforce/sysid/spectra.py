"""Frequency response and coherence by averaged modified periodograms (sections 3.3.2-3.3.3).

The estimates of eq. 17-18::

    H(m) = Phi_uz(m) / Phi_uu(m)        C(m) = |Phi_uz(m)|^2 / (Phi_uu(m) Phi_zz(m))

with each Phi the average of K modified periodograms (Welch's method, eq. 19-22):
segments of L samples starting D apart, the segment mean removed, a Hamming
window (eq. 23, the periodic form 0.54 - 0.46 cos(2 pi n / L)), 50 % overlap.
:func:`frequency_response` computes them with :func:`scipy.signal.welch` and
:func:`scipy.signal.csd`; :func:`thesis_spectra` writes eq. 19-22 out with numpy
and is kept as the reference the scipy path is tested and benchmarked against.

Spectral densities are one-sided, in (units)^2 / Hz; frequencies in Hz.
Phase is reported unwrapped (across the coherent band, placed so that its trend at 0 Hz lies
in (-180, 180] degrees) and in the thesis' display, which resets to 0 each time
the lag passes -360 degrees (:func:`display_phase`).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Literal

import numpy as np
from scipy import signal as sps

from ..control import units
from . import _checks
from ._checks import SysidError

STANDARD_GRAVITY = 9.80665
"""m/s^2 per g."""
ACCELEROMETER_BAND = (0.6, 10.0)
"""Hz: where the thesis' acceleration-derived responses are valid (section 3.4)."""
DEFAULT_SEGMENT = 256
"""L, samples: 7 segments of 1024 samples at 50 % overlap, bins 0.1395 Hz apart."""
DEFAULT_COHERENCE_THRESHOLD = 0.9
BAND_GAP = 2
"""Bins below the threshold that may interrupt the coherent band without ending it."""

Sensor = Literal["accelerometer", "second_difference"]


@dataclass
class FrequencyResponse:
    """An estimated frequency response ``h`` from u to z, with its spectra and coherence.

    Attributes:
        freqs: Bin frequencies m / (L T), Hz, m = 0..L/2; shape (L/2 + 1,).
        h: Complex response Phi_uz / Phi_uu, units of z per unit of u.
        coherence: |Phi_uz|^2 / (Phi_uu Phi_zz), in [0, 1].
        puu, pzz: One-sided auto-spectral densities, (u units)^2/Hz and (z units)^2/Hz.
        puz: One-sided cross-spectral density, conj(U) Z.
        segment, overlap, segments: L, L - D and K of eq. 19-22.
        samples_used: (K - 1) D + L; the tail of the record beyond it is not used.
        coherence_threshold: Bins at or above it form the coherent band.
        valid_band: (low, high) Hz outside which the estimate is not valid
            (e.g. 0.6-10 Hz for acceleration-derived responses), or None.
        band: (low, high) Hz: the longest run of bins (m >= 1) inside ``valid_band``
            with coherence >= ``coherence_threshold`` (gaps of up to ``BAND_GAP`` bins
            bridged, their bins left out); None if there is none.
        note: How the response was derived (e.g. "acceleration -> displacement").
    """

    freqs: np.ndarray
    h: np.ndarray
    coherence: np.ndarray
    puu: np.ndarray
    pzz: np.ndarray
    puz: np.ndarray
    segment: int
    overlap: int
    segments: int
    samples_used: int
    coherence_threshold: float = DEFAULT_COHERENCE_THRESHOLD
    valid_band: tuple[float, float] | None = None
    band: tuple[float, float] | None = field(default=None, init=False)
    note: str = ""

    def __post_init__(self):
        mask = self._band_mask()
        if mask.any():
            idx = np.flatnonzero(mask)
            self.band = (float(self.freqs[idx[0]]), float(self.freqs[idx[-1]]))
        else:
            self.band = None

    def _band_mask(self) -> np.ndarray:
        ok = np.isfinite(self.coherence) & (self.coherence >= self.coherence_threshold) & np.isfinite(self.h)
        ok[0] = False
        if self.valid_band is not None:
            lo, hi = self.valid_band
            ok &= (self.freqs >= lo) & (self.freqs <= hi)
        return _longest_run(ok, BAND_GAP)

    @property
    def in_band(self) -> np.ndarray:
        """Boolean mask of the coherent band's bins (bins of a short gap inside it excluded)."""
        return self._band_mask()

    @property
    def magnitude(self) -> np.ndarray:
        return np.abs(self.h)

    @property
    def phase_deg(self) -> np.ndarray:
        """Unwrapped phase, degrees.

        The phase is unwrapped across the coherent band's bins only (noisy bins
        cannot add spurious turns) and placed so that the band's straight-line
        trend, extrapolated to 0 Hz, lies within (-180, 180] degrees (a plant with a
        positive static gain, as every plant here). Bins outside the band take the
        turn nearest to that trend. Without a band, plain unwrapping from the first bin.
        """
        finite = np.isfinite(self.h)
        wrapped = np.degrees(np.angle(np.where(finite, self.h, 1.0)))
        idx = np.flatnonzero(self.in_band)
        if idx.size < 2:
            ph = np.degrees(np.unwrap(np.radians(wrapped)))
            ph -= 360.0 * np.round(ph[min(1, ph.size - 1)] / 360.0)
            return np.where(finite, ph, np.nan)
        f = self.freqs
        band = np.degrees(np.unwrap(np.radians(wrapped[idx])))
        slope, intercept = np.polyfit(f[idx], band, 1)
        turns = 360.0 * np.round(intercept / 360.0)
        band -= turns
        intercept -= turns
        trend = np.where((f >= f[idx[0]]) & (f <= f[idx[-1]]), np.interp(f, f[idx], band), intercept + slope * f)
        ph = wrapped + 360.0 * np.round((trend - wrapped) / 360.0)
        ph[idx] = band
        return np.where(finite, ph, np.nan)

    @property
    def phase_display_deg(self) -> np.ndarray:
        """Phase as the thesis' figures show it (reset to 0 after -360 degrees)."""
        return display_phase(self.phase_deg)

    def at(self, freqs_hz) -> tuple[np.ndarray, np.ndarray]:
        """(magnitude, unwrapped phase in degrees) at ``freqs_hz``, linearly interpolated between finite bins."""
        f = np.asarray(freqs_hz, dtype=float)
        ok = np.isfinite(self.h)
        return (np.interp(f, self.freqs[ok], self.magnitude[ok]),
                np.interp(f, self.freqs[ok], self.phase_deg[ok]))

    def to_dict(self) -> dict:
        return _checks.jsonable(
            {
                "freqs": self.freqs,
                "magnitude": self.magnitude,
                "phase_deg": self.phase_deg,
                "phase_display_deg": self.phase_display_deg,
                "real": self.h.real,
                "imag": self.h.imag,
                "coherence": self.coherence,
                "puu": self.puu,
                "pzz": self.pzz,
                "segment": self.segment,
                "overlap": self.overlap,
                "segments": self.segments,
                "samples_used": self.samples_used,
                "coherence_threshold": self.coherence_threshold,
                "valid_band": self.valid_band,
                "band": self.band,
                "note": self.note,
            }
        )


def _longest_run(mask: np.ndarray, max_gap: int = 0) -> np.ndarray:
    """Keep the True bins of the run with the most True bins, runs closer than ``max_gap`` + 1 bins merged."""
    out = np.zeros_like(mask)
    idx = np.flatnonzero(mask)
    if idx.size == 0:
        return out
    breaks = np.flatnonzero(np.diff(idx) > max_gap + 1)
    starts = np.concatenate(([0], breaks + 1))
    stops = np.concatenate((breaks + 1, [idx.size]))
    i = int(np.argmax(stops - starts))
    out[idx[starts[i]:stops[i]]] = True
    return out


def display_phase(phase_deg):
    """The thesis' phase display: each time the lag passes -360 degrees it is reset to 0.

    ``phase + 360 * max(0, floor(-phase / 360))``: -40 stays -40, -360 shows 0,
    -400 shows -40; positive phases are left alone.
    """
    p = np.asarray(phase_deg, dtype=float)
    return p + 360.0 * np.maximum(0.0, np.floor(-p / 360.0))


def _segmenting(n: int, segment: int, overlap: float) -> tuple[int, int, int]:
    if not isinstance(segment, (int, np.integer)) or segment < 4:
        raise SysidError(f"segment: must be an integer number of samples >= 4, got {segment!r}")
    if not 0 <= overlap < 1:
        raise SysidError(f"overlap: must be a fraction in [0, 1), got {overlap!r}")
    if n < segment:
        raise SysidError(
            f"u: {n} samples is too short for one segment of {segment} samples; record more or use a shorter segment"
        )
    nover = int(round(segment * overlap))
    step = segment - nover
    k = (n - segment) // step + 1
    return nover, k, (k - 1) * step + segment


def frequency_response(
    u,
    z,
    *,
    period: float = units.SAMPLE_PERIOD,
    segment: int = DEFAULT_SEGMENT,
    overlap: float = 0.5,
    window: str = "hamming",
    coherence_threshold: float = DEFAULT_COHERENCE_THRESHOLD,
    valid_band: tuple[float, float] | None = None,
) -> FrequencyResponse:
    """Estimate H and C from an input record u and an output record z (eq. 17-23).

    Args:
        u: Commanded displacement per tick, shape (N,).
        z: Measured output per tick (displacement, force or acceleration), shape (N,).
        period: T, s.
        segment: L, samples per segment.
        overlap: Fraction of L shared by consecutive segments (thesis: 0.5).
        window: Any :func:`scipy.signal.get_window` name; the thesis' is "hamming".
        coherence_threshold: Defines the coherent band (see :class:`FrequencyResponse`).
        valid_band: (low, high) Hz to restrict the coherent band to, or None.

    Raises:
        SysidError: mismatched lengths, non-finite samples, a record shorter than
            one segment, or a constant input or output.
    """
    u, z = _checks.pair(u, z, min_length=4)
    period = _checks.period(period)
    nover, k, used = _segmenting(u.size, segment, overlap)
    _checks.not_constant("u", u)
    _checks.not_constant("z", z)
    fs = 1.0 / period
    kw = dict(fs=fs, window=window, nperseg=segment, noverlap=nover, detrend="constant")
    freqs, p = sps.welch(np.vstack((u, z)), axis=-1, **kw)
    _, puz = sps.csd(u, z, **kw)
    puu, pzz = p
    tiny = np.finfo(float).tiny
    with np.errstate(invalid="ignore", divide="ignore"):
        h = np.where(puu > tiny, puz / puu, np.nan)
        coh = np.where((puu > tiny) & (pzz > tiny), np.abs(puz) ** 2 / (puu * pzz), np.nan)
    return FrequencyResponse(
        freqs=freqs, h=h, coherence=coh, puu=puu, pzz=pzz, puz=puz, segment=segment, overlap=nover,
        segments=k, samples_used=used, coherence_threshold=coherence_threshold, valid_band=valid_band,
    )


def thesis_spectra(u, z, *, segment: int = DEFAULT_SEGMENT, overlap: float = 0.5):
    """Eq. 19-23 written out: (Phi_uu, Phi_zz, Phi_uz) at m = 0..L/2, two-sided periodogram scaling.

    Segments X_k(n) = X(n + (k-1) D) with their means removed, Hamming window
    W(n) = 0.54 - 0.46 cos(2 pi n / L), F_k(m) = (1/L) sum X_k W e^(-j 2 pi m n / L),
    I_k = (L / U) |F_k|^2 with U = (1/L) sum W^2, Phi = mean over k. The cross
    spectrum uses conj(F_k^u) F_k^z. scipy's one-sided densities equal these times
    2 T (times T at m = 0 and m = L/2); H and C are the same.
    """
    u, z = _checks.pair(u, z, min_length=4)
    nover, k, _ = _segmenting(u.size, segment, overlap)
    step = segment - nover
    n = np.arange(segment)
    w = 0.54 - 0.46 * np.cos(2 * np.pi * n / segment)
    big_u = 1.0 / segment * np.sum(w**2)
    m = np.arange(segment // 2 + 1)
    kernel = np.exp(-2j * np.pi * np.outer(n, m) / segment) / segment
    sums = np.zeros((3, m.size), dtype=complex)
    for i in range(k):
        xs = []
        for x in (u, z):
            seg = x[i * step:i * step + segment]
            xs.append(((seg - seg.mean()) * w) @ kernel)
        fu, fz = xs
        sums[0] += np.abs(fu) ** 2
        sums[1] += np.abs(fz) ** 2
        sums[2] += np.conj(fu) * fz
    scale = segment / big_u / k
    phi_uu, phi_zz, phi_uz = sums * scale
    return phi_uu.real, phi_zz.real, phi_uz


def displacement_factor(freqs_hz, *, sensor: Sensor = "accelerometer", period: float = units.SAMPLE_PERIOD,
                        mm_per_unit: float = 1.0) -> np.ndarray:
    """Factor taking an acceleration in g to a displacement in the input's units, per frequency.

    ``"accelerometer"`` (a real sensor, section 3.3.2 step 6): -g / omega^2.
    ``"second_difference"`` (samples synthesised as (x[k+1] - 2 x[k] + x[k-1]) / T^2,
    see :func:`grindforce.sysid.experiment.second_difference_g`): the exact inverse
    -g T^2 / (4 sin^2(omega T / 2)), which differs from -g / omega^2 by the
    difference's attenuation (0.99 at 1.1 Hz, 0.81 at 8.9 Hz).
    ``mm_per_unit`` is the size of the displacement unit in mm (1 for mm, 0.03125 for counts).
    NaN at 0 Hz.
    """
    f = np.asarray(freqs_hz, dtype=float)
    g_mm = STANDARD_GRAVITY * 1000.0 / mm_per_unit
    omega = 2 * np.pi * f
    with np.errstate(divide="ignore", invalid="ignore"):
        if sensor == "accelerometer":
            fac = -g_mm / omega**2
        elif sensor == "second_difference":
            fac = -g_mm * period**2 / (4.0 * np.sin(omega * period / 2.0) ** 2)
        else:
            raise SysidError(f"sensor: must be 'accelerometer' or 'second_difference', got {sensor!r}")
    return np.where(f > 0, fac, np.nan)


def acceleration_to_displacement(
    fr: FrequencyResponse,
    *,
    sensor: Sensor = "accelerometer",
    period: float = units.SAMPLE_PERIOD,
    mm_per_unit: float = 1.0,
    valid_band: tuple[float, float] | None = ACCELEROMETER_BAND,
) -> FrequencyResponse:
    """Turn a response from u to acceleration (g) into one from u to displacement (step 6 of 3.3.2).

    Each component of H is multiplied by -1/omega^2 (with the g to mm/s^2
    conversion); the coherence is unchanged. The result carries ``valid_band``
    (default 0.6-10 Hz, where the thesis' acceleration-derived responses hold) so
    the band is reported with the estimate, and bins outside it are never part of
    the coherent band used by the fits.
    """
    fac = displacement_factor(fr.freqs, sensor=sensor, period=period, mm_per_unit=mm_per_unit)
    return replace(
        fr, h=fr.h * fac, pzz=fr.pzz * np.abs(fac) ** 2, puz=fr.puz * fac, valid_band=valid_band,
        note=f"acceleration (g) -> displacement by the {sensor} inverse",
    )

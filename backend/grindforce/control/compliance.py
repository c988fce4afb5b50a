"""The exponential compliance of the disk, backing and robot (thesis section 5).

Force as a function of the net deflection of the disk (eq. 25, 29, 67)::

    P(d) =  (b/a) (exp(a d) - 1)      d >= 0
    P(d) = -(b/a) (exp(-a d) - 1)     d <  0

and its inverse, the change in deflection that takes the force from v1 to v2
(eq. 39-40, 68), ``R(v2, v1) = R(v2, 0) - R(v1, 0)``.

Eq. 68 as printed has two typos: its second case reads ln[(b - a v2)/(b - a v1)]
and its fourth ln[(b - a v2)(b - a v1)/b^2] without the leading minus; both
contradict eq. 67 and the laboratory code of appendix B, which has
ln[(b - a v1)/(b - a v2)] and -ln[(b - a v2)(b + a v1)/b^2]. This module
follows eq. 67 and appendix B, so that R is exactly the inverse of P.

Every function takes Python floats (computed with :mod:`math`, which keeps a
per-tick controller fast) or numpy arrays of any shape (computed elementwise,
used by the batch simulator); ``a`` and ``b`` may themselves be arrays that
broadcast against the argument, so a batch can carry a different model per pass.

Units: deflection in mm, force in N, ``a`` in 1/mm, ``b`` in N/mm (the
stiffness at zero force). Thesis units (counts, dN) convert with
:func:`ExponentialCompliance.from_thesis`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

from . import units

Branches = Literal["symmetric", "single"]

_EXP_LIMIT = 700.0
"""Largest exponent passed to exp: keeps forces finite (about 1e304 b/a) for any deflection."""


def _is_scalar(x) -> bool:
    return isinstance(x, (float, int))


@dataclass(frozen=True)
class ExponentialCompliance:
    """Exponential compliance model F = (b/a)(exp(a d) - 1).

    Attributes:
        a: Exponent, 1/mm (thesis 0.011 /count = 0.352 /mm). Must be > 0.
        b: Stiffness at zero force, N/mm (thesis 0.17 dN/count = 0.544 N/mm). Must be > 0.
        branches: ``"symmetric"`` (eq. 67: the negative branch mirrors the positive
            one, the model every control law uses) or ``"single"`` (the one
            exponential branch of the appendix A CTRL-C program, defined for forces
            above -b/a; used to reproduce that program literally).
    """

    a: float
    b: float
    branches: Branches = "symmetric"

    def __post_init__(self):
        a = np.asarray(self.a, dtype=float)
        b = np.asarray(self.b, dtype=float)
        if not np.all(np.isfinite(a)) or np.any(a <= 0):
            raise ValueError(f"compliance a must be finite and > 0 (1/mm), got {self.a!r}")
        if not np.all(np.isfinite(b)) or np.any(b <= 0):
            raise ValueError(f"compliance b must be finite and > 0 (N/mm), got {self.b!r}")
        if self.branches not in ("symmetric", "single"):
            raise ValueError(f"compliance branches must be 'symmetric' or 'single', got {self.branches!r}")

    # -- construction -----------------------------------------------------
    @classmethod
    def from_thesis(cls, a_per_count: float, b_dn_per_count: float, branches: Branches = "symmetric"):
        """Build from the thesis' units: a in 1/count, b in dN/count."""
        return cls(units.a_from_thesis(a_per_count), units.b_from_thesis(b_dn_per_count), branches)

    def to_thesis(self) -> tuple[float, float]:
        """(a in 1/count, b in dN/count)."""
        return units.a_to_thesis(self.a), units.b_to_thesis(self.b)

    @property
    def is_batch(self) -> bool:
        return np.ndim(self.a) > 0 or np.ndim(self.b) > 0

    # -- P: force from deflection (eq. 29, 67) ----------------------------
    def force(self, d):
        """Force P(d, 0) in N for a deflection d in mm (eq. 67)."""
        a, b = self.a, self.b
        if _is_scalar(d) and _is_scalar(a) and _is_scalar(b):
            if self.branches == "single":
                return (b / a) * math.expm1(min(a * d, _EXP_LIMIT))
            if d >= 0.0:
                return (b / a) * math.expm1(min(a * d, _EXP_LIMIT))
            return -(b / a) * math.expm1(min(-a * d, _EXP_LIMIT))
        d = np.asarray(d, dtype=float)
        if self.branches == "single":
            return (b / a) * np.expm1(np.minimum(a * d, _EXP_LIMIT))
        mag = (b / a) * np.expm1(np.minimum(a * np.abs(d), _EXP_LIMIT))
        return np.copysign(mag, d)

    # -- R: deflection from force (eq. 34, 39-40, 68) ---------------------
    def deflection(self, v):
        """Deflection R(v, 0) in mm that produces the force v in N (eq. 34, 68).

        The single branch is defined above -b/a only: below it a float raises ValueError
        and an array gives NaN.
        """
        a, b = self.a, self.b
        if _is_scalar(v) and _is_scalar(a) and _is_scalar(b):
            if self.branches == "single":
                try:
                    return math.log1p(a * v / b) / a
                except ValueError:
                    raise ValueError(
                        f"force {v!r} N is at or below -b/a = {-b / a:.6g} N, the asymptote of the single "
                        "exponential branch: this model (branches='single') cannot invert it"
                    ) from None
            if v >= 0.0:
                return math.log1p(a * v / b) / a
            return -math.log1p(-a * v / b) / a
        v = np.asarray(v, dtype=float)
        if self.branches == "single":
            with np.errstate(invalid="ignore", divide="ignore"):
                return np.log1p(a * v / b) / a
        return np.copysign(np.log1p(a * np.abs(v) / b) / a, v)

    def change(self, v2, v1):
        """R(v2, v1): change in deflection, mm, that takes the force from v1 to v2 (eq. 40, 68)."""
        return self.deflection(v2) - self.deflection(v1)

    def predict(self, y, in_flight):
        """Force after the deflection that gives y changes by in_flight mm: P(R(y, 0) + in_flight).

        This is the estimated future force psi of eq. 51-53.
        """
        return self.force(self.deflection(y) + in_flight)

    # -- stiffness (eq. 26, 27) --------------------------------------------
    def stiffness_at_deflection(self, d):
        """dP/dd = b exp(a |d|) in N/mm (eq. 26)."""
        a, b = self.a, self.b
        if self.branches == "single":
            arg = a * d
        else:
            arg = a * (abs(d) if _is_scalar(d) else np.abs(d))
        if _is_scalar(arg) and _is_scalar(b):
            return b * math.exp(min(arg, _EXP_LIMIT))
        return b * np.exp(np.minimum(arg, _EXP_LIMIT))

    def stiffness_at_force(self, f):
        """Stiffness as a function of force, a |F| + b in N/mm (eq. 27, 35, 36)."""
        if self.branches == "single":
            return self.a * f + self.b
        return self.a * (abs(f) if _is_scalar(f) else np.abs(f)) + self.b


def _thesis(a, b) -> ExponentialCompliance:
    return ExponentialCompliance.from_thesis(a, b)


PRESETS: dict[str, tuple[float, float, str]] = {
    # name: (a 1/count, b dN/count, where the thesis uses it)
    "thesis-sec5": (0.011, 0.1, "section 5, eq. 25: the A = 200 compliance test"),
    "thesis-a0.011-b0.17": (0.011, 0.17, "section 6.4-6.8 simulations and figures 53-55"),
    "thesis-a0.012-b0.2": (0.012, 0.2, "section 6.6 and 6.8 experiments (figures 37-40, 52, 56)"),
    "thesis-stiff-a0.02-b0.2": (0.02, 0.2, "figures 47-49: the stiff side of the mismatch study"),
    "thesis-soft-a0.01-b0.1": (0.01, 0.1, "figures 47-49: the soft side of the mismatch study"),
    "thesis-fig51-plant-a0.014-b0.17": (0.014, 0.17, "figure 51: plant of the modelling-error study"),
}
"""Named thesis parameter sets, in the thesis' units (a 1/count, b dN/count)."""


def preset(name: str) -> ExponentialCompliance:
    """A named thesis compliance (see :data:`PRESETS`), in product units."""
    try:
        a, b, _ = PRESETS[name]
    except KeyError:
        raise KeyError(f"unknown compliance preset {name!r}; known: {', '.join(PRESETS)}") from None
    return _thesis(a, b)

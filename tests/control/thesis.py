"""The thesis' equations written out literally, as references for the tests.

These are deliberately independent re-statements (plain :mod:`math`, thesis notation),
not calls into :mod:`grindforce.control`.
"""

from __future__ import annotations

import math


def eq67_force(a: float, b: float, d: float) -> float:
    """P(Delta, 0), eq. 67."""
    if d >= 0:
        return (b / a) * (math.exp(a * d) - 1)
    return -(b / a) * (math.exp(-a * d) - 1)


def eq67_deflection(a: float, b: float, v: float) -> float:
    """R(v, 0): eq. 34 for v >= 0 and its mirror image below zero."""
    if v >= 0:
        return (1 / a) * math.log((a / b) * v + 1)
    return -(1 / a) * math.log(-(a / b) * v + 1)


def eq68_corrected(a: float, b: float, v2: float, v1: float) -> float:
    """R(v2, v1), mm, case by case: eq. 68 as corrected by appendix B's ``reg()``.

    Printed eq. 68 (section 6.8.8) against appendix B (with di_0 = v2, di_1 = v1):

    1. v2, v1 >= 0: (1/a) ln[(a v2 + b)/(a v1 + b)]. Printed correctly.
    2. v2, v1 < 0: printed (1/a) ln[(b - a v2)/(b - a v1)] -- the ratio is upside down;
       appendix B has ``invm*log((b-m*di_1)/(b-m*di_0))`` = (1/a) ln[(b - a v1)/(b - a v2)].
    3. v2 >= 0 > v1: (1/a) ln[(a v2 + b)(b - a v1)/b^2]. Printed correctly; appendix B's
       ``log(movb*di_0 - mmobb*di_0*di_1 + 1 - movb*di_1)`` is the same product expanded.
    4. v2 < 0 <= v1: printed (1/a) ln[(b - a v2)(b - a v1)/b^2] -- the leading minus is missing
       and the second factor has the wrong sign; appendix B has
       ``-invm*log(movb*di_1 - mmobb*di_0*di_1 + 1 - movb*di_0)`` = -(1/a) ln[(b - a v2)(b + a v1)/b^2].

    (Appendix B's ``mmobb = m*m/b*b`` parses in C as (m*m/b)*b = m^2, not m^2/b^2; the expansion
    only factorises as above with m^2/b^2, which is what is used here.)
    """
    if v2 >= 0 and v1 >= 0:
        return math.log((a * v2 + b) / (a * v1 + b)) / a
    if v2 < 0 and v1 < 0:
        return math.log((b - a * v1) / (b - a * v2)) / a
    if v2 >= 0 > v1:
        return math.log((a * v2 + b) * (b - a * v1) / b**2) / a
    return -math.log((b - a * v2) * (b + a * v1) / b**2) / a


def eq68_printed(a: float, b: float, v2: float, v1: float) -> float:
    """Eq. 68 exactly as printed in the thesis (with its typos), for the documentation test."""
    if v2 >= 0 and v1 >= 0:
        return math.log((a * v2 + b) / (a * v1 + b)) / a
    if v2 < 0 and v1 < 0:
        return math.log((b - a * v2) / (b - a * v1)) / a
    if v2 >= 0 > v1:
        return math.log((a * v2 + b) * (b - a * v1) / b**2) / a
    return math.log((b - a * v2) * (b - a * v1) / b**2) / a


def appendix_a(n=142, h=0.028, a=50.0, w=3.14, m=0.02, b=0.20, mmod=0.01, bmod=0.10, gain=0.14, noise=0.0):
    """The CTRL-C program of appendix A, line by line, 1-indexed as in the thesis.

    Thesis units throughout: forces in dN, displacements in counts. Note that ``a`` is the
    amplitude of the reference (dN) and ``m``/``mmod`` are the compliance exponents (1/count)
    of the plant and the model; ``b``/``bmod`` their stiffness at zero force (dN/count).
    The plant is the program's single exponential branch y = (b/m)(exp(m(u - d)) - 1),
    which lets the workpiece pull (down to -b/m).

    Returns (r, y, u, yhat) for i = 1..n as 0-indexed lists of n values (index i - 1).
    """
    assert noise == 0.0, "rand('normal') is not reproduced"
    r = {}
    k = -1
    for i in range(1, (n + 10) + 1):
        k = k + 1
        r[i] = a * (1 - math.cos(w * k * h))
    k = -1
    initc = (1 / mmod) * math.log((mmod * r[5] + bmod) / bmod)
    du1 = du2 = du3 = du4 = du5 = 0.0
    lastu = 0.0
    y, us, yhats = {}, {}, {}
    for i in range(1, n + 1):
        k = k + 1
        du = du1
        du1 = du2
        du2 = du3
        du3 = du4
        du4 = du5
        u = lastu + du
        lastu = u
        d = 0
        dl = du1 + du2 + du3 + du4  # "del" in the program
        y[i] = noise * 0.0 + (b / m) * (math.exp(m * (u - d)) - 1)
        yhat = (y[i] + bmod / mmod) * math.exp(mmod * dl) - bmod / mmod
        if i < 6:
            ri4 = r[i + 4]
        else:
            ri4 = (1 - gain) * r[i + 4] + gain * yhat
        du5 = (1 / mmod) * math.log((mmod * r[i + 5] + bmod) / (mmod * ri4 + bmod))
        if i == 1:
            du5 = du5 + initc
        us[i], yhats[i] = u, yhat
    return ([r[i] for i in range(1, n + 1)], [y[i] for i in range(1, n + 1)],
            [us[i] for i in range(1, n + 1)], [yhats[i] for i in range(1, n + 1)])

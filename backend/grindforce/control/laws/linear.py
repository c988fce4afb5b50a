"""The linear laws of sections 6.4-6.7: P, PI, PI with feedforward, gain scheduling, MRAS.

All of them act on the force error e_k = r_k - y_k and the running sum
I_k = I_(k-1) + e_k (the z/(z-1) of figure 27), and return the correction
that reaches the compliance n ticks later.
"""

from __future__ import annotations

from .base import Controller


class Proportional(Controller):
    """Proportional control, eq. 30: u_(k+n) = K (r_k - y_k).

    Closed loop on a linear stiffness P: Y/R = KP / (z^n + KP), stable iff KP < 1 (eq. 31-32).

    Args:
        gain: K, mm/N (the thesis' count/dN times 0.3125).
    """

    kind = "proportional"

    def __init__(self, reference, delay, model, *, gain):
        super().__init__(reference, delay, model)
        self.gain = gain

    def step(self, k, y):
        self.u = u = self.gain * (self._r[k] - y)
        return u


class PI(Controller):
    """PI control, figure 27: H(z) = K (1 + z / (Ti (z - 1))).

    u_(k+n) = K (e_k + I_k / Ti), I_k = sum of e_0..e_k. The characteristic equation is
    eq. 33; the integrator makes the loop seek the surface from a gap (section 6.4).

    Args:
        gain: K, mm/N.
        integral_time: Ti, ticks (> 0).
    """

    kind = "pi"

    def __init__(self, reference, delay, model, *, gain, integral_time):
        super().__init__(reference, delay, model)
        self.gain = gain
        self.integral_time = integral_time
        self._sum = self._zero

    def _closed_loop(self, k, y):
        e = self._r[k] - y
        self._sum = s = self._sum + e
        return e + s / self.integral_time

    def step(self, k, y):
        self.u = u = self.gain * self._closed_loop(k, y)
        return u


class PILinearFeedforward(PI):
    """PI with linear feedforward, section 6.5, figure 33.

    u_(k+n) = K (e_k + I_k / Ti) + R r_(k+n): the reference advanced n ticks through
    a constant compliance R (the reciprocal of an average stiffness).

    Args:
        gain: K, mm/N.
        integral_time: Ti, ticks.
        feedforward_compliance: R, mm/N.
    """

    kind = "pi_linear_ff"

    def __init__(self, reference, delay, model, *, gain, integral_time, feedforward_compliance):
        super().__init__(reference, delay, model, gain=gain, integral_time=integral_time)
        self.feedforward_compliance = feedforward_compliance

    def step(self, k, y):
        u_ff = self.feedforward_compliance * self._r[k + self.delay]
        self.u = u = self.gain * self._closed_loop(k, y) + u_ff
        return u


class PIGainScheduled(PI):
    """PI with nonlinear feedforward and gain scheduling on the reference, section 6.6, figure 36.

    u_(k+n) = (K / Phi_k) (e_k + I_k / Ti) + R(r_(k+n), 0), with the stiffness estimate
    Phi_k = a r_k + b (eq. 35) and the inverse compliance R of eq. 34. The schedule
    multiplies the integrator's output, so a large integrated error grows as Phi falls
    (the windup the thesis describes for figure 39).

    Args:
        gain: K, dimensionless (the loop gain K P_a / Phi).
        integral_time: Ti, ticks.
        feedforward: Add R(r_(k+n), 0); figure 42 runs without it.
    """

    kind = "pi_gain_scheduled"

    def __init__(self, reference, delay, model, *, gain, integral_time, feedforward=True):
        super().__init__(reference, delay, model, gain=gain, integral_time=integral_time)
        self.feedforward = feedforward

    def stiffness_estimate(self, k, y):
        return self.model.stiffness_at_force(self._r[k])

    def step(self, k, y):
        phi = self.stiffness_estimate(k, y)
        u = (self.gain / phi) * self._closed_loop(k, y)
        if self.feedforward:
            u = u + self.model.deflection(self._r[k + self.delay])
        self.u = u
        return u


class ModelReferenceAdaptive(PIGainScheduled):
    """Model-reference adaptive gain on the output, section 6.7, eq. 36.

    As :class:`PIGainScheduled` but with the stiffness estimated from the measured
    force, Phi_k = a y_k + b (eq. 36; a |y_k| + b so noise below zero cannot make it
    vanish). The thesis found it oscillatory (figure 42 B); it ran without feedforward.
    """

    kind = "mras"

    def __init__(self, reference, delay, model, *, gain, integral_time, feedforward=False):
        super().__init__(reference, delay, model, gain=gain, integral_time=integral_time, feedforward=feedforward)

    def stiffness_estimate(self, k, y):
        return self.model.stiffness_at_force(y)

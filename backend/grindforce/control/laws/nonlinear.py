"""The inverted-plant laws of section 6.8: open loop (eq. 48) and nonlinear designs #1-#3.

All of them command changes of displacement du_(k+n) = R(r_(k+n), v) and
accumulate them, u_(k+n) = phi + sum du, with the initial condition
phi = R(r_(n-1), 0) of eq. 47 added at the first tick. They differ in the force v
the change starts from:

* open loop, eq. 48: v = r_(k+n-1), the reference itself;
* design #1, eq. 50: v = y_k, the measured force (unstable or a limit cycle: it
  corrects n times before feedback);
* design #2, eq. 51-54: v = psi_(k+n-1) = P(R(y_k, 0) + du_(k+1) + ... + du_(k+n-1)),
  the force predicted once the n-1 commands still in flight have arrived;
* design #3, eq. 63-69 (the thesis' controller): v = (1 - K) r_(k+n-1) + K psi_(k+n-1).

Designs #1-#3 start open loop for the first n ticks (eq. 69's note: feedback
cannot arrive before the first command does).
"""

from __future__ import annotations

from .base import Controller


class OpenLoop(Controller):
    """Open-loop inverted plant, eq. 48: du_(k+n) = R(r_(k+n), r_(k+n-1)), u_(k+n) = phi + sum du.

    The measurement is ignored; the nonlinear law with K = 0 reduces to it.
    """

    kind = "open_loop"

    def step(self, k, y):
        n, r, model = self.delay, self._r, self.model
        du = model.change(r[k + n], r[k + n - 1])
        if k == 0:
            du = du + model.deflection(r[n - 1])  # phi, eq. 47
        self.u = u = self.u + du
        return u


class _Memory(Controller):
    """Shared state of the designs: the n-1 changes still in flight (eq. 52)."""

    has_prediction = True

    def __init__(self, reference, delay, model, *, open_loop_start=True):
        super().__init__(reference, delay, model)
        self.open_loop_start = open_loop_start
        self._in_flight = [self._zero] * (self.delay - 1)  # oldest first
        self.du = self._zero

    def start_force(self, k, y, psi):
        """The force v of du_(k+n) = R(r_(k+n), v) once feedback has started."""
        raise NotImplementedError

    def step(self, k, y):
        n, r, model = self.delay, self._r, self.model
        flight = self._in_flight
        in_flight = sum(flight[1:], flight[0]) if flight else self._zero
        # eq. 51-53: Lambda_k = R(y_k, 0); Lambda_(k+n-1) = Lambda_k + in flight; psi = P(Lambda).
        self.psi = psi = model.predict(y, in_flight)
        if k < n and self.open_loop_start:
            v = r[k + n - 1]
        else:
            v = self.start_force(k, y, psi)
        du = model.change(r[k + n], v)
        if k == 0:
            du = du + model.deflection(r[n - 1])  # phi, eq. 47
        if flight:
            flight.pop(0)
            flight.append(du)
        self.du = du
        self.u = u = self.u + du
        return u


class NonlinearDesign1(_Memory):
    """Design #1, eq. 50: du_(k+n) = R(r_(k+n), y_k). Shown by the thesis to be unstable."""

    kind = "nonlinear_design1"
    has_prediction = False

    def start_force(self, k, y, psi):
        return y


class NonlinearDesign2(_Memory):
    """Design #2, eq. 51-54: du_(k+n) = R(r_(k+n), psi_(k+n-1)); the memory of commands in flight."""

    kind = "nonlinear_design2"

    def start_force(self, k, y, psi):
        return psi


class Nonlinear(_Memory):
    """The thesis' nonlinear controller, design #3, eq. 63-69.

    du_(k+n) = R(r_(k+n), Psi), Psi = (1 - K) r_(k+n-1) + K psi_(k+n-1),
    psi_(k+n-1) = P(R(y_k, 0) + du_(k+1) + ... + du_(k+n-1)), u_(k+n) = phi + sum du,
    open loop (K = 0) for the first n ticks. K = 1 is design #2, K = 0 open loop.
    The thesis chose K = 0.14 from an acceptable 0.1 < K < 0.2.

    Args:
        gain: K, dimensionless, 0..1.
        open_loop_start: Run the first n ticks open loop (eq. 69).
    """

    kind = "nonlinear"

    def __init__(self, reference, delay, model, *, gain, open_loop_start=True):
        super().__init__(reference, delay, model, open_loop_start=open_loop_start)
        self.gain = gain

    def start_force(self, k, y, psi):
        K = self.gain
        return (1.0 - K) * self._r[k + self.delay - 1] + K * psi

"""Cells: a robot and its force sensor behind one interface (:mod:`.base`).

Backends: :mod:`.simulated` (the core's plant), :mod:`.valii_astek` (VAL-II ALTER +
Astek FS6 over serial lines), :mod:`.rsi_netft` (KUKA RSI + ATI Net F/T over UDP).
Each hardware backend is layered: transport (:mod:`.transport`), framer (one
module per wire format, ``*_framer``), session (timing, sequence numbers,
timeouts), cell. Pick one from settings with :func:`.factory.make_cell`.
"""

"""The 28 ms control loop: its worker process, clocks, pass state machine and safety supervisor.

Public surface::

    from grindforce.loop import LoopSupervisor, SafetyLimits, CommandResult, PassState

See :mod:`grindforce.loop.supervisor` for the API and its events,
:mod:`grindforce.loop.passes` for the states, :mod:`grindforce.loop.safety` for
the trips, :mod:`grindforce.loop.runner` for one pass tick by tick.
"""

from .passes import CommandResult, PassState
from .runner import COLUMNS, PassRunner
from .safety import SafetyLimits
from .supervisor import LoopError, LoopSupervisor

__all__ = ["LoopSupervisor", "LoopError", "SafetyLimits", "CommandResult", "PassState", "PassRunner", "COLUMNS"]

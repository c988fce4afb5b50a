"""Pick and build a cell from its settings (``kind``: "simulated" | "valii_astek" | "rsi_netft")."""

from __future__ import annotations

import functools

from pydantic import TypeAdapter

from .base import Cell
from .config import CellConfig, RsiNetftCellConfig, SimulatedCellConfig, ValiiAstekCellConfig

_ADAPTER = TypeAdapter(CellConfig)


def parse_cell_config(data) -> SimulatedCellConfig | ValiiAstekCellConfig | RsiNetftCellConfig:
    """A cell config from a dict (or one already validated); pydantic's ValidationError names bad fields."""
    if isinstance(data, (SimulatedCellConfig, ValiiAstekCellConfig, RsiNetftCellConfig)):
        return data
    return _ADAPTER.validate_python(data)


def make_cell(config, spec=None) -> Cell:
    """The cell a config describes, not yet connected.

    Args:
        config: A cell config (or its dict).
        spec: The RunSpec of the pass; the simulated cell takes its plant and
            disturbance from it (required for ``kind: simulated``), hardware ignores it.
    """
    config = parse_cell_config(config)
    if isinstance(config, SimulatedCellConfig):
        if spec is None:
            raise ValueError("a simulated cell needs the run spec (its plant and disturbance)")
        from .simulated import SimulatedCell

        return SimulatedCell.from_spec(spec, config.options)
    if isinstance(config, ValiiAstekCellConfig):
        from .valii_astek import ValiiAstekCell

        return ValiiAstekCell(config)
    from .rsi_netft import RsiNetftCell

    return RsiNetftCell(config)


def cell_factory(config):
    """A picklable ``factory(spec) -> Cell`` for the loop worker (PassRunner, LoopSupervisor)."""
    return functools.partial(make_cell, parse_cell_config(config))


__all__ = ["make_cell", "cell_factory", "parse_cell_config", "CellConfig"]

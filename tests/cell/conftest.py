"""Fixtures of the hardware-in-the-loop tests (the harness itself is hil_harness.py)."""

from __future__ import annotations

import pytest
from .hil_harness import Emulator

from grindforce.control.spec import RunSpec


@pytest.fixture
def emulator():
    started: list[Emulator] = []

    def start(*args: str) -> Emulator:
        emu = Emulator(list(args))
        started.append(emu)
        return emu

    yield start
    for emu in started:
        emu.kill()


@pytest.fixture
def spec_file(tmp_path):
    def write(spec: RunSpec) -> str:
        path = tmp_path / f"spec{len(list(tmp_path.iterdir()))}.json"
        path.write_text(spec.model_dump_json())
        return str(path)

    return write

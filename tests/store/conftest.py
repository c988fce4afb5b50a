from __future__ import annotations

import pytest

from grindforce.store import migrate
from grindforce.store.db import make_engine, make_sessionmaker


@pytest.fixture
def engine(tmp_path):
    """A fresh SQLite file in WAL mode, migrated to head."""
    eng = make_engine(f"sqlite:///{tmp_path / 'gf.db'}")
    migrate.upgrade(eng)
    yield eng
    eng.dispose()


@pytest.fixture
def sessions(engine):
    return make_sessionmaker(engine)


@pytest.fixture
def session(sessions):
    with sessions() as s:
        yield s

"""Alembic environment: the grindforce models' metadata and the settings' database URL."""

from __future__ import annotations

from logging.config import fileConfig

from alembic import context

from grindforce.store.db import make_engine
from grindforce.store.models import Base

config = context.config
target_metadata = Base.metadata


def _url() -> str:
    url = config.get_main_option("sqlalchemy.url")
    if url:
        return url
    from grindforce.settings import load_settings

    return load_settings().database_url


def _configure(**kw) -> None:
    context.configure(
        target_metadata=target_metadata,
        render_as_batch=True,  # SQLite alters tables by copying them
        compare_type=True,
        **kw,
    )


def run_offline() -> None:
    _configure(url=_url(), literal_binds=True)
    with context.begin_transaction():
        context.run_migrations()


def run_online() -> None:
    engine = config.attributes.get("engine")
    if engine is None:  # the alembic CLI: log like it usually does
        if config.config_file_name:
            fileConfig(config.config_file_name, disable_existing_loggers=False)
        engine = make_engine(_url())
    with engine.connect() as connection:
        _configure(connection=connection)
        with context.begin_transaction():
            context.run_migrations()
        connection.commit()


if context.is_offline_mode():
    run_offline()
else:
    run_online()

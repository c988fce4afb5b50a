"""``grindforce migrate``: bring the database to the newest schema (Alembic migrations in ``migrations/``)."""

from __future__ import annotations

from ._server import add_config_argument, settings_from


def register(sub):
    p = sub.add_parser("migrate", help="apply pending database migrations",
                       description="Apply pending database migrations (the server also does so at startup).")
    add_config_argument(p)
    p.add_argument("--check", action="store_true", help="only report; exit 1 when migrations are pending")
    p.set_defaults(func=run)


def run(args) -> int:
    from sqlalchemy.engine import make_url

    from ..store import migrate
    from ..store.db import make_engine

    settings = settings_from(args)
    engine = make_engine(settings.database_url)
    where = make_url(settings.database_url).render_as_string(hide_password=True)
    try:
        if args.check:
            current, head = migrate.current_revision(engine), migrate.head_revision()
            print(f"{where}: at {current or 'empty'}, newest {head}")
            return 1 if current != head else 0
        before, after = migrate.upgrade(engine)
        msg = f"already at {after}" if before == after else f"migrated from {before or 'empty'} to {after}"
        print(f"{where}: {msg}")
        return 0
    finally:
        engine.dispose()

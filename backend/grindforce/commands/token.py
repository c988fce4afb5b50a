"""``grindforce token``: issue an API token from the machine that holds the database.

For when the first admin's token (printed once at the first start) is lost, or to
give a script its own token without the browser. Whoever can write the database
file can do this anyway; the event is audited.
"""

from __future__ import annotations

from ._server import add_config_argument, settings_from


def register(sub):
    p = sub.add_parser("token", help="issue an API token for a user (created if missing)",
                       description="Issue an API token for a user, creating the user if missing. "
                                   "The token is printed once.")
    add_config_argument(p)
    p.add_argument("--user", default="admin", help="user name (default admin)")
    p.add_argument("--role", default="admin", choices=["viewer", "operator", "engineer", "admin"],
                   help="role of a new user (an existing user keeps theirs)")
    p.add_argument("--label", default="issued on the command line")
    p.set_defaults(func=run)


def run(args) -> int:
    from sqlalchemy import select

    from ..errors import CliError
    from ..store import crud, migrate
    from ..store.db import make_engine, make_sessionmaker
    from ..store.models import Role, User

    settings = settings_from(args)
    engine = make_engine(settings.database_url)
    try:
        if migrate.pending(engine):
            raise CliError("the database is not at the newest schema: run `grindforce migrate` first")
        with make_sessionmaker(engine)() as session:
            user = session.scalar(select(User).where(User.name == args.user))
            if user is None:
                user = crud.create_user(session, name=args.user, role=Role(args.role))
            elif not user.active:
                raise CliError(f"user {args.user!r} is disabled")
            row, secret = crud.issue_token(session, user=user, label=args.label)
            crud.record_audit(session, action="tokens.create_cli", result="ok", user=user,
                              target=f"token:{row.id}", new={"user": user.name, "role": user.role.value,
                                                             "label": args.label}, client="command line")
            session.commit()
        print(f"token for {user.name} ({user.role.value}), shown once:\n{secret}\n"
              f"open: {settings.base_url}/#token={secret}")
        return 0
    finally:
        engine.dispose()

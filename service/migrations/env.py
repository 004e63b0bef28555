"""Alembic environment: runs the packaged migrations on the engine the service hands over.

``service.db.upgrade_database`` puts the engine in ``config.attributes["engine"]``; the ``alembic`` CLI
can be used too with ``-x url=sqlite:///...``.
"""

from __future__ import annotations

from alembic import context
from sqlalchemy import Engine, create_engine

from service.models import Base

config = context.config
target_metadata = Base.metadata


def _engine() -> Engine:
    engine: Engine | None = config.attributes.get("engine")
    if engine is not None:
        return engine
    url = context.get_x_argument(as_dictionary=True).get("url") or config.get_main_option("sqlalchemy.url")
    if not url:
        raise RuntimeError("no database: pass -x url=... or call service.db.upgrade_database")
    return create_engine(url)


def run_migrations_online() -> None:
    with _engine().connect() as connection:
        # render_as_batch: SQLite cannot ALTER most things; batch mode copies the table instead.
        context.configure(connection=connection, target_metadata=target_metadata, render_as_batch=True)
        with context.begin_transaction():
            context.run_migrations()
        connection.commit()


if context.is_offline_mode():
    raise RuntimeError("offline (SQL script) migrations are not supported; run them against a database")
run_migrations_online()

"""Console script ``wheelchair-nav``: ``serve`` runs the API; ``migrate`` only upgrades the database."""

from __future__ import annotations

import argparse
import logging
import sys

from pydantic import ValidationError

from service.settings import Settings


def serve(settings: Settings, host: str | None = None, port: int | None = None) -> None:
    import uvicorn

    from service.app import create_app

    logging.basicConfig(level=settings.log_level.upper(), format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    uvicorn.run(
        create_app(settings),
        host=host or settings.host,
        port=settings.port if port is None else port,
        log_level=settings.log_level.lower(),
        access_log=settings.access_log,
        # One process: the trip runner and its chairs live in it; several workers would each drive them.
        workers=1,
        timeout_graceful_shutdown=5,
    )


def migrate(settings: Settings) -> None:
    from service.db import make_engine, upgrade_database

    engine = make_engine(settings)
    upgrade_database(engine)
    engine.dispose()
    print(f"database at {settings.database_url} is up to date")


def load_settings_or_exit() -> Settings:
    try:
        return Settings()
    except ValidationError as error:
        # Only field names and messages: the input could be API_KEYS, which must never be printed.
        for problem in error.errors(include_input=False, include_url=False):
            name = "WHEELCHAIR_NAV_" + ".".join(str(part) for part in problem["loc"]).upper()
            print(f"wheelchair-nav: bad setting {name}: {problem['msg']}", file=sys.stderr)
        raise SystemExit(2) from None


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="wheelchair-nav",
        description="Scheduled autonomous wheelchair navigation service. Settings come from WHEELCHAIR_NAV_* "
        "environment variables (DATABASE_URL, API_KEYS, TIME_SCALE, CONTROL_HZ, ...).",
    )
    commands = parser.add_subparsers(dest="command", required=True)
    serve_parser = commands.add_parser("serve", help="run the HTTP API and the trip runner")
    serve_parser.add_argument("--host", help="address to bind (default WHEELCHAIR_NAV_HOST or 127.0.0.1)")
    serve_parser.add_argument("--port", type=int, help="port (default WHEELCHAIR_NAV_PORT or 8000)")
    commands.add_parser("migrate", help="create or upgrade the database schema and exit")
    return parser


def main(argv: list[str] | None = None) -> int:
    arguments = build_parser().parse_args(argv)
    settings = load_settings_or_exit()
    if arguments.command == "serve":
        serve(settings, arguments.host, arguments.port)
    elif arguments.command == "migrate":
        migrate(settings)
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Console script ``wheelchair-nav``: ``serve`` runs the API; ``migrate`` only upgrades the database."""

from __future__ import annotations

import argparse
import logging
import os
import re
import sys
from types import FrameType

from pydantic import ValidationError

from service.settings import Role, Settings


def serve(settings: Settings, host: str | None = None, port: int | None = None) -> None:
    import uvicorn

    from service.app import create_app
    from service.http.http_guard import HttpLimits, protocol_class

    logging.basicConfig(level=settings.log_level.upper(), format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    app = create_app(settings)

    class Server(uvicorn.Server):
        def handle_exit(self, sig: int, frame: FrameType | None) -> None:
            super().handle_exit(sig, frame)
            # Open event streams never end by themselves: end them now, or the graceful shutdown would wait for
            # them (up to its timeout) before the control plane hands its floors over. Their clients reconnect,
            # to another process if there is one, and resume with Last-Event-ID.
            hub = getattr(app.state, "event_hub", None)
            if hub is not None:
                hub.end_streams()

    config = uvicorn.Config(
        app,
        host=host or settings.host,
        port=settings.port if port is None else port,
        log_level=settings.log_level.lower(),
        access_log=settings.access_log,
        # One process: the control plane and its chairs live in it; several workers would each drive them.
        workers=1,
        timeout_graceful_shutdown=5,
        http=protocol_class(HttpLimits(
            max_header_bytes=settings.max_header_bytes,
            max_header_count=settings.max_header_count,
            header_timeout_s=settings.header_timeout_s,
            body_timeout_s=settings.body_timeout_s,
        )),
    )
    Server(config).run()


def migrate(settings: Settings) -> None:
    from service.db import make_engine, upgrade_database

    engine = make_engine(settings)
    upgrade_database(engine)
    engine.dispose()
    print(f"database at {settings.database_url} is up to date")


def _api_key_fragments() -> list[str]:
    """The pieces of the API_KEYS variable that could be a key, longest first (what ``_redact`` hides)."""
    # pydantic-settings reads the variable case-insensitively, so look it up the same way.
    raw = " ".join(value for name, value in os.environ.items() if name.upper() == "WHEELCHAIR_NAV_API_KEYS")
    roles = {role.value for role in Role}
    fragments = {piece for piece in re.split(r"[\s,:]+", raw) if len(piece) >= 4 and piece.lower() not in roles}
    return sorted(fragments, key=len, reverse=True)


def _redact(message: str, fragments: list[str]) -> str:
    # Belt and braces: the validators never quote API_KEYS, but a message that ever did must not print a key.
    # Whole tokens only, so that a (refused) key such as "short" does not garble the word "shorter".
    for fragment in fragments:
        message = re.sub(rf"(?<![\w-]){re.escape(fragment)}(?![\w-])", "<hidden>", message)
    return message


def load_settings_or_exit() -> Settings:
    try:
        return Settings()
    except ValidationError as error:
        # Only field names and messages, never pydantic's ``input``: it could be API_KEYS, which must never be
        # printed (nor could a misordered "key:role" entry, which is why the messages hold positions only).
        fragments = _api_key_fragments()
        for problem in error.errors(include_input=False, include_url=False, include_context=False):
            name = "WHEELCHAIR_NAV_" + ".".join(str(part) for part in problem["loc"]).upper()
            message = problem["msg"].removeprefix("Value error, ")  # pydantic's prefix says nothing to a user
            print(f"wheelchair-nav: bad setting {name}: {_redact(message, fragments)}", file=sys.stderr)
        raise SystemExit(2) from None


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="wheelchair-nav",
        description="Scheduled autonomous wheelchair navigation service. Settings come from WHEELCHAIR_NAV_* "
        "environment variables (DATABASE_URL, API_KEYS, TIME_SCALE, CONTROL_HZ, ...).",
    )
    commands = parser.add_subparsers(dest="command", required=True)
    serve_parser = commands.add_parser("serve", help="run the HTTP API and the control plane")
    serve_parser.add_argument("--host", help="address to bind (default WHEELCHAIR_NAV_HOST or 127.0.0.1)")
    serve_parser.add_argument("--port", type=int, help="port (default WHEELCHAIR_NAV_PORT or 8000)")
    commands.add_parser("migrate", help="create or upgrade the database schema and exit")
    commands.add_parser("chair-sim", add_help=False,
                        help="a simulated ROS chair behind rosbridge v2, with fault injection (see chair-sim -h)")
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] == ["chair-sim"]:
        # A tool of its own (no service settings): its options are its own parser's.
        from service.tools.chair_sim import main as chair_sim

        return chair_sim(argv[1:])
    arguments = build_parser().parse_args(argv)
    settings = load_settings_or_exit()
    if arguments.command == "serve":
        serve(settings, arguments.host, arguments.port)
    elif arguments.command == "migrate":
        migrate(settings)
    return 0


if __name__ == "__main__":
    sys.exit(main())

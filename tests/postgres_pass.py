"""The database tests again on PostgreSQL (`make test` runs this after the main pass).

    .venv/bin/python tests/postgres_pass.py TEST_FILES...

Uses WHEELCHAIR_NAV_TEST_POSTGRES (an admin URL, default postgresql://postgres@127.0.0.1:5432/postgres);
every test gets a database of its own, dropped at the end. Without a server there it says so and skips
(exit 0): the embedded default, SQLite, is what the main pass tests — except in CI (CI=true), where a
missing server fails the run.
"""

from __future__ import annotations

import os
import subprocess
import sys

DEFAULT_ADMIN_URL = "postgresql://postgres@127.0.0.1:5432/postgres"


def main(argv: list[str]) -> int:
    url = os.environ.get("WHEELCHAIR_NAV_TEST_POSTGRES") or DEFAULT_ADMIN_URL
    try:
        import psycopg

        with psycopg.connect(url, connect_timeout=3) as connection:
            version = connection.execute("SHOW server_version").fetchone()[0]
    except Exception as error:
        where = f"no PostgreSQL at {url.split('@')[-1]} ({type(error).__name__})"
        if os.environ.get("CI", "").lower() in ("1", "true", "yes"):
            # In CI the server is part of the machine (.ci/run starts it): not reaching it is a failure.
            print(f"postgres pass FAILED: {where}; CI must run the PostgreSQL tests", flush=True)
            return 1
        print(f"postgres pass skipped: {where}; set WHEELCHAIR_NAV_TEST_POSTGRES to an admin URL to run it",
              flush=True)
        return 0
    print(f"postgres pass: PostgreSQL {version} at {url.split('@')[-1]}", flush=True)
    env = {**os.environ, "WHEELCHAIR_NAV_TEST_POSTGRES": url}
    return subprocess.call([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", *argv], env=env)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))

"""``python -m service.tools.demo`` (what ``make run`` calls): a working service on the embedded defaults.

SQLite under ./var/, the care-home floor plan and two simulated chairs loaded when absent, and — when
WHEELCHAIR_NAV_API_KEYS is unset — a caregiver key and a viewer key printed to the terminal (printed for the
person starting the demo, never logged). Those keys are kept in ./var/demo-api-keys (mode 0600; another file
with ``--keys-file``) and reused at the next start, so a dashboard left signed in keeps working after a
restart; delete the file for new keys.

It says what it is doing while it prepares — the database, compiling the planner, starting the control
plane and the pre-flight workers — and prints the address, the keys and the examples only once the service
answers. The planner's kernels are compiled here, once, before the service starts: numba caches them on
disk, so the control plane and the pre-flight workers then load them instead of each compiling its own copy
at the same time (on a cold cache that was minutes of three processes competing for the cores).
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import secrets
import sys
import tempfile
import threading
import time
import urllib.request
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from pydantic import SecretStr

from floorplans import FloorPlan, load_plan
from service.chairs.schemas import ChairCreate, Pose
from service.chairs.service import create_chair
from service.cli import load_settings_or_exit, serve
from service.db import make_engine, make_session_factory, unit_of_work, upgrade_database
from service.floorplans.service import create_plan, find_plan_by_name
from service.settings import Role, Settings, parse_api_keys

#: How often the start-up asks the service whether it answers yet, s.
READY_POLL_S = 0.25
DEMO_PLAN = "care_home"
DEMO_CHAIRS = ("chair-1", "chair-2")
# Next to the default database (./var/wheelchair_nav.db), which git ignores too.
DEFAULT_KEYS_FILE = Path("var/demo-api-keys")
KEYS_FILE_MODE = 0o600  # the file holds a caregiver key: nobody but its owner may read it
_KEYS_FILE_HEADER = ("# wheelchair-nav demo API keys (python -m service.tools.demo): role:key per line; delete for new "
                     "keys\n")


@dataclass(frozen=True)
class DemoKeys:
    """The demo's generated keys and what became of their file (for the banner)."""

    keys: dict[Role, str]
    path: Path
    reused: bool
    problem: str | None = None  # why an existing file was not reused (never quotes its contents)


def read_keys_file(path: Path) -> dict[Role, str]:
    """The caregiver and viewer keys in ``path``; ValueError saying why they are unusable (no key quoted).

    FileNotFoundError when there is no file; other OSErrors (a directory, no permission) propagate.
    """
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError:
        raise ValueError("it is not UTF-8 text") from None
    lines = [line.strip() for line in text.splitlines()]
    # The same rules as WHEELCHAIR_NAV_API_KEYS (length, one key per entry), so a reused key is never refused.
    keys = parse_api_keys(",".join(line for line in lines if line and not line.startswith("#")))
    by_role = {key.role: key.secret for key in keys}
    if len(keys) != len(Role) or set(by_role) != set(Role):
        raise ValueError("it must hold exactly one caregiver key and one viewer key")
    return by_role


def write_keys_file(path: Path, keys: dict[Role, str]) -> None:
    """Write ``keys`` to ``path`` atomically with mode 0600, creating its directory when missing."""
    path.parent.mkdir(parents=True, exist_ok=True)
    # mkstemp creates the file 0600 from the start (no moment where another user could open it), and the
    # rename means a crash mid-write leaves the old file or none, never a half-written one.
    descriptor, temporary = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(descriptor, "w", encoding="utf-8") as file:
            file.write(_KEYS_FILE_HEADER + "".join(f"{role.value}:{keys[role]}\n" for role in Role))
            file.flush()
            os.fsync(file.fileno())
        os.chmod(temporary, KEYS_FILE_MODE)
        os.replace(temporary, path)
    except BaseException:
        Path(temporary).unlink(missing_ok=True)
        raise


def load_or_create_demo_keys(path: Path) -> DemoKeys:
    """Reuse the keys in ``path``, or generate and store new ones when it is missing or unusable.

    An unusable file (not role:key lines, a key under 16 characters, a role missing or a key shared) is
    replaced rather than refused: its keys could not sign anyone in anyway (the settings would refuse them),
    so no working session is lost, and the demo must start without the user editing files. The banner says
    that it happened and why.
    """
    problem: str | None = None
    try:
        keys = read_keys_file(path)
    except FileNotFoundError:
        pass
    except ValueError as error:
        # The rule only (the advice after ";" is about choosing WHEELCHAIR_NAV_API_KEYS, not this file).
        problem = str(error).split(";", 1)[0].replace("API_KEYS entry", "key entry")
    else:
        if path.stat().st_mode & 0o777 != KEYS_FILE_MODE:
            os.chmod(path, KEYS_FILE_MODE)  # e.g. copied with a umask of 022: tighten instead of leaking
        return DemoKeys(keys=keys, path=path, reused=True)
    keys = {role: secrets.token_urlsafe(24) for role in Role}
    write_keys_file(path, keys)
    return DemoKeys(keys=keys, path=path, reused=False, problem=problem)


def demo_chair_poses(plan: FloorPlan) -> list[Pose]:
    """Park the demo chairs on the plan's first destinations (those are clear of obstacles by validation)."""
    spots = plan.destinations[: len(DEMO_CHAIRS)]
    while len(spots) < len(DEMO_CHAIRS):
        spots.append(plan.destinations[0])
    return [Pose(x=spot.x, y=spot.y, theta=0.0) for spot in spots]


def demo_destination(plan: FloorPlan) -> str:
    """Where the printed example sends chair 1: the lounge when the plan has one."""
    names = plan.destination_names
    return next((name for name in names if name.casefold() == "lounge"), names[-1])


def preload(settings: Settings) -> tuple[int, list[int]]:
    """Store the care-home plan and the two demo chairs unless they exist; returns (plan id, chair ids)."""
    from sqlalchemy import select

    from service.chairs.models import ChairRecord

    engine = make_engine(settings)
    try:
        upgrade_database(engine)
        with unit_of_work(make_session_factory(engine)) as session:
            plan = load_plan(DEMO_PLAN)
            record = find_plan_by_name(session, plan.name) or create_plan(session, plan)
            chair_ids = []
            for name, pose in zip(DEMO_CHAIRS, demo_chair_poses(plan), strict=True):
                chair = session.scalar(select(ChairRecord).where(ChairRecord.name == name))
                if chair is None:
                    chair = create_chair(session, ChairCreate(name=name, floorplan_id=record.id, pose=pose))
                chair_ids.append(chair.id)
            return record.id, chair_ids
    finally:
        engine.dispose()


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m service.tools.demo",
        description="The service on its embedded defaults, with the care home and two simulated chairs.",
    )
    parser.add_argument(
        "--keys-file",
        type=Path,
        default=DEFAULT_KEYS_FILE,
        help=f"where the generated API keys are kept and reused when WHEELCHAIR_NAV_API_KEYS is unset "
        f"(default {DEFAULT_KEYS_FILE})",
    )
    return parser


def key_banner(demo_keys: DemoKeys | None) -> list[str]:
    if demo_keys is None:
        return ["  keys           from WHEELCHAIR_NAV_API_KEYS"]
    if demo_keys.reused:
        state = "reused; delete it for new keys"
    elif demo_keys.problem:
        state = f"was unusable ({demo_keys.problem}): new keys written"
    else:
        state = "new keys written; reused at the next start"
    return [
        f"  caregiver key  {demo_keys.keys[Role.CAREGIVER]}",
        f"  viewer key     {demo_keys.keys[Role.VIEWER]}",
        f"  keys file      {demo_keys.path.resolve()} ({state})",
    ]


def say(text: str) -> None:
    """One line of the start-up's progress, at once (the terminal may be a pipe)."""
    print(text, flush=True)


def compile_planner(settings: Settings) -> float:
    """Compile (or load from numba's on-disk cache) every planner kernel in this process; seconds taken."""
    from planner.warm_up import warm_up

    started = time.monotonic()
    warm_up(settings.control_period_s * settings.time_scale)
    return time.monotonic() - started


def answers(url: str) -> bool:
    """Whether the service at ``url`` answers ``GET /healthz`` (it does once its start-up is complete).

    urllib rather than httpx: httpx logs every request at INFO, and the demo logs at INFO."""
    try:
        with urllib.request.urlopen(f"{url}/healthz", timeout=2.0) as answer:
            return bool(answer.status == 200)
    except (OSError, ValueError):
        return False


class Announcement:
    """The banner with the address, printed once: when uvicorn says it serves (its start-up is complete and it
    listens), or when ``GET /healthz`` first answers, whichever comes first."""

    def __init__(self, lines: list[str], started: float) -> None:
        self.lines = lines
        self.started = started
        self._lock = threading.Lock()
        self.done = False

    def __call__(self) -> None:
        with self._lock:
            if self.done:
                return
            self.done = True
        say("\n".join([f"  ready after {time.monotonic() - self.started:.0f} s", *self.lines]))


class AnnounceWhenServing(logging.Filter):
    """On uvicorn's own logger: its "Uvicorn running on ..." comes once the application's start-up is complete
    and the socket listens; the banner is printed just before that line."""

    def __init__(self, announcement: Announcement) -> None:
        super().__init__()
        self.announcement = announcement

    def filter(self, record: logging.LogRecord) -> bool:
        if record.getMessage().startswith("Uvicorn running on"):
            self.announcement()
        return True


def announce_when_ready(url: str, announcement: Announcement,
                        ready: Callable[[str], bool] = answers) -> threading.Thread:
    """A thread that prints the announcement as soon as the service at ``url`` answers (never before)."""

    def wait() -> None:
        while not announcement.done and not ready(url):
            time.sleep(READY_POLL_S)
        announcement()

    thread = threading.Thread(target=wait, name="demo-ready", daemon=True)
    thread.start()
    return thread


def main(argv: list[str] | None = None) -> None:
    arguments = build_parser().parse_args(argv)
    settings = load_settings_or_exit()
    started = time.monotonic()
    say("wheelchair-nav demo: getting ready (the first start on a machine compiles the planner, which can take "
        "a few minutes; later starts take seconds)")
    demo_keys: DemoKeys | None = None
    if not settings.parsed_api_keys:
        try:
            demo_keys = load_or_create_demo_keys(arguments.keys_file)
        except OSError as error:
            # A directory in the way, no permission: say which file, then stop (no key in the message).
            print(f"wheelchair-nav demo: cannot use keys file {arguments.keys_file}: {error.strerror}", file=sys.stderr)
            raise SystemExit(2) from None
        raw_keys = ",".join(f"{role.value}:{key}" for role, key in demo_keys.keys.items())
        settings = Settings(api_keys=SecretStr(raw_keys))
    # The keys at once (they do not depend on the service); the address only once the service answers.
    say("\n".join(key_banner(demo_keys)))
    say(f"  1/3 database: {settings.database_url} (migrations, the care home and the demo chairs)")
    plan_id, chair_ids = preload(settings)
    say("  2/3 planner: compiling its kernels with numba, or loading them from the cache")
    took = compile_planner(settings)
    say(f"      planner ready in {took:.0f} s")
    workers = settings.preflight_processes
    say(f"  3/3 service: starting the control plane and {workers} pre-flight worker process"
        f"{'' if workers == 1 else 'es'} on {settings.host}:{settings.port}; the address follows once it answers")
    plan_destination = demo_destination(load_plan(DEMO_PLAN))
    host = "localhost" if settings.host in ("127.0.0.1", "0.0.0.0") else settings.host
    url = f"http://{host}:{settings.port}"
    local_url = f"http://127.0.0.1:{settings.port}" if settings.host in ("127.0.0.1", "0.0.0.0") else url
    caregiver = demo_keys.keys[Role.CAREGIVER] if demo_keys else "<your caregiver key>"
    banner = [
        "",
        f"wheelchair-nav demo at {url}   (dashboard; API docs: {url}/docs)",
        f"  database  {settings.database_url}",
        f"  floor plan id {plan_id} ({DEMO_PLAN}); simulated chairs {', '.join(map(str, chair_ids))}",
        f"  time scale {settings.time_scale:g}×, {settings.control_hz:g} Hz control",
        *key_banner(demo_keys),
        "",
        "try:",
        f'  curl -H "Authorization: Bearer {caregiver}" {url}/floorplans/{plan_id}/destinations',
        f'  curl -H "Authorization: Bearer {caregiver}" -H "Content-Type: application/json" \\',
        "       -d '" + json.dumps({"chair_id": chair_ids[0], "destination": plan_destination}) + f"' {url}/navigate",
        f'  curl -H "Authorization: Bearer {caregiver}" {url}/trips/1',
        "",
    ]
    announcement = Announcement(banner, started)
    logging.getLogger("uvicorn.error").addFilter(AnnounceWhenServing(announcement))
    announce_when_ready(local_url, announcement)
    serve(settings)


if __name__ == "__main__":
    main()

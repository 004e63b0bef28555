"""The demo's generated API keys survive a restart: kept in var/demo-api-keys (mode 0600) and reused.

Most tests run the demo's ``main`` with the server and the database preload replaced (a start-up up to the
point where it would serve); one starts the real demo twice and signs in to the second with the first's key.
"""

from __future__ import annotations

import os
import re
import stat
import subprocess
import sys
import time
from pathlib import Path

import httpx
import pytest

from floorplans import sample_plan_names
from service.settings import MIN_API_KEY_LENGTH, Role, Settings
from service.tools import demo

from .live_server import free_port

pytestmark = pytest.mark.live

REPOSITORY = Path(__file__).resolve().parents[2]


def file_mode(path: Path) -> int:
    return stat.S_IMODE(path.stat().st_mode)


def start_up(
    argv: list[str], monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> tuple[Settings, str]:
    """One demo start-up without the server or the database: the settings it would serve with, its banner."""
    served: list[Settings] = []
    monkeypatch.setattr(demo, "serve", served.append)
    monkeypatch.setattr(demo, "preload", lambda settings: (1, [1, 2]))
    demo.main(argv)
    assert len(served) == 1
    return served[0], capsys.readouterr().out


def printed_keys(banner: str) -> tuple[str, str]:
    caregiver = re.search(r"caregiver key\s+(\S+)", banner)
    viewer = re.search(r"viewer key\s+(\S+)", banner)
    assert caregiver and viewer, banner
    return caregiver.group(1), viewer.group(1)


@pytest.fixture
def demo_directory(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """A fresh working directory without any WHEELCHAIR_NAV_* setting, as `make run` from a clean clone."""
    for name in list(os.environ):
        if name.upper().startswith("WHEELCHAIR_NAV_"):
            monkeypatch.delenv(name)
    monkeypatch.chdir(tmp_path)
    return tmp_path


def test_two_start_ups_use_the_same_keys_from_a_0600_file(
    demo_directory: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    first_settings, first_banner = start_up([], monkeypatch, capsys)
    keys_file = demo_directory / "var" / "demo-api-keys"
    assert keys_file.is_file()
    assert file_mode(keys_file) == 0o600
    assert f"keys file      {keys_file.resolve()} (new keys written" in first_banner

    second_settings, second_banner = start_up([], monkeypatch, capsys)
    assert printed_keys(second_banner) == printed_keys(first_banner)
    assert f"keys file      {keys_file.resolve()} (reused" in second_banner
    assert file_mode(keys_file) == 0o600

    served = [[(key.role, key.secret) for key in s.parsed_api_keys] for s in (first_settings, second_settings)]
    caregiver, viewer = printed_keys(first_banner)
    assert served[0] == served[1] == [(Role.CAREGIVER, caregiver), (Role.VIEWER, viewer)]
    assert min(len(caregiver), len(viewer)) >= MIN_API_KEY_LENGTH and caregiver != viewer


def test_keys_file_location_is_an_argument(
    demo_directory: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    elsewhere = demo_directory / "state" / "nested" / "keys"
    _, banner = start_up(["--keys-file", str(elsewhere)], monkeypatch, capsys)
    assert elsewhere.is_file() and file_mode(elsewhere) == 0o600  # directories created as needed
    assert str(elsewhere.resolve()) in banner
    assert not (demo_directory / "var").exists()


def test_keys_from_the_environment_write_no_file(
    demo_directory: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.setenv("WHEELCHAIR_NAV_API_KEYS", "caregiver:chosen-caregiver-key-01,viewer:chosen-viewer-key-0002")
    settings, banner = start_up([], monkeypatch, capsys)
    assert "keys           from WHEELCHAIR_NAV_API_KEYS" in banner
    assert "chosen-caregiver-key-01" not in banner
    assert [key.secret for key in settings.parsed_api_keys] == ["chosen-caregiver-key-01", "chosen-viewer-key-0002"]
    assert not (demo_directory / "var").exists()


@pytest.mark.parametrize(
    ("content", "reason"),
    [
        pytest.param(b"", "exactly one caregiver key and one viewer key", id="empty"),
        pytest.param(b"caregiver:tiny-one\nviewer:tiny-two\n", "shorter than 16 characters", id="short-keys"),
        pytest.param(b"tiny-one-but-long-enough:caregiver\n", "unknown role", id="misordered"),
        pytest.param(b"caregiver:only-a-caregiver-key-0123\n", "exactly one caregiver key and one viewer key",
                     id="viewer-missing"),
        pytest.param(b"caregiver:the-same-key-for-both\nviewer:the-same-key-for-both\n", "repeats the key",
                     id="shared"),
        pytest.param(b"\xff\xfe\x00garbage", "not UTF-8 text", id="binary"),
    ],
)
def test_an_unusable_keys_file_is_replaced_and_the_banner_says_why(
    demo_directory: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
    content: bytes,
    reason: str,
) -> None:
    # Replaced rather than refused: keys the settings would refuse cannot have signed anyone in, so nothing
    # that worked is lost, and `make run` still starts without the user having to edit or delete files.
    keys_file = demo_directory / "var" / "demo-api-keys"
    keys_file.parent.mkdir()
    keys_file.write_bytes(content)
    _, banner = start_up([], monkeypatch, capsys)
    assert "was unusable (" in banner and reason in banner and "new keys written" in banner
    assert "tiny-one" not in banner and "the-same-key-for-both" not in banner  # the old text is never quoted
    assert file_mode(keys_file) == 0o600
    new_keys = demo.read_keys_file(keys_file)  # what was written is valid and is what the banner shows
    assert tuple(new_keys[role] for role in Role) == printed_keys(banner)
    _, again = start_up([], monkeypatch, capsys)
    assert printed_keys(again) == printed_keys(banner) and "(reused" in again


def test_a_readable_keys_file_is_tightened_to_0600(tmp_path: Path) -> None:
    keys_file = tmp_path / "demo-api-keys"
    keys_file.write_text("caregiver:kept-caregiver-key-0001\nviewer:kept-viewer-key-0002\n")
    keys_file.chmod(0o644)
    kept = demo.load_or_create_demo_keys(keys_file)
    assert kept.reused and kept.keys == {Role.CAREGIVER: "kept-caregiver-key-0001", Role.VIEWER: "kept-viewer-key-0002"}
    assert file_mode(keys_file) == 0o600


def test_a_keys_file_that_cannot_be_used_stops_the_demo_clearly(
    demo_directory: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    (demo_directory / "var" / "demo-api-keys").mkdir(parents=True)  # a directory where the file belongs
    with pytest.raises(SystemExit) as exited:
        start_up([], monkeypatch, capsys)
    assert exited.value.code == 2
    error = capsys.readouterr().err
    assert error.startswith("wheelchair-nav demo: cannot use keys file var/demo-api-keys: "), error


def test_var_is_ignored_by_git() -> None:
    if not (REPOSITORY / ".git").exists():
        pytest.skip("not a git checkout")
    ignored = subprocess.run(
        ["git", "-C", str(REPOSITORY), "check-ignore", "-q", "var/demo-api-keys"], check=False, timeout=30
    )
    assert ignored.returncode == 0, "var/ (the demo's keys and database) must be in .gitignore"


def run_demo_until_serving(directory: Path, port: int, log_path: Path) -> tuple[subprocess.Popen[bytes], str]:
    env = {name: value for name, value in os.environ.items() if not name.upper().startswith("WHEELCHAIR_NAV_")}
    env.update(
        WHEELCHAIR_NAV_PORT=str(port),
        WHEELCHAIR_NAV_ACCESS_LOG="false",
        WHEELCHAIR_NAV_WARM_UP_PLANNER="false",
        WHEELCHAIR_NAV_PREFLIGHT_PROCESSES="0",
    )
    with log_path.open("wb") as log:
        process = subprocess.Popen(
            [sys.executable, "-m", "service.tools.demo"], env=env, stdout=log, stderr=subprocess.STDOUT, cwd=directory
        )
    deadline = time.monotonic() + 30
    while "Uvicorn running" not in log_path.read_text():
        assert process.poll() is None, log_path.read_text()
        assert time.monotonic() < deadline, log_path.read_text()
        time.sleep(0.1)
    return process, log_path.read_text()


@pytest.mark.skipif(demo.DEMO_PLAN not in sample_plan_names(), reason="the care-home sample plan is not shipped")
def test_a_key_from_before_a_restart_still_signs_in(tmp_path: Path) -> None:
    port = free_port()
    process, first = run_demo_until_serving(tmp_path, port, tmp_path / "first.log")
    process.kill()
    process.wait(timeout=10)
    process, second = run_demo_until_serving(tmp_path, port, tmp_path / "second.log")
    try:
        caregiver, viewer = printed_keys(first)
        assert printed_keys(second) == (caregiver, viewer)
        assert str((tmp_path / "var" / "demo-api-keys").resolve()) in second
        url = f"http://127.0.0.1:{port}"
        for key in (caregiver, viewer):
            response = httpx.get(f"{url}/chairs", headers={"Authorization": f"Bearer {key}"}, timeout=5)
            assert response.status_code == 200, response.text
    finally:
        process.kill()
        process.wait(timeout=10)

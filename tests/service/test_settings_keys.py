"""WHEELCHAIR_NAV_API_KEYS: short and shared keys are refused, and no error ever quotes a key.

Every refusal names the entry's position and the rule. The misordered ``<key>:caregiver`` case matters most:
its "role" is the secret, and the old message quoted it on stderr.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from pydantic import ValidationError

from service import cli
from service.settings import MIN_API_KEY_LENGTH, Role, Settings, parse_api_keys

SECRET = "s3cr3t-KEY-value"  # 16 characters: long enough, so only its position in the entry is wrong
GOOD = "caregiver:good-caregiver-key-0123,viewer:good-viewer-key-4567"

# (raw API_KEYS, the whole message, the text that must never appear in it)
REFUSED = [
    pytest.param(
        f"{SECRET}:caregiver",
        "API_KEYS entry 1 has an unknown role; write role:key with role one of caregiver, viewer",
        SECRET,
        id="misordered",
    ),
    pytest.param(
        f"caregiver:good-caregiver-key-0123, {SECRET}:viewer",
        "API_KEYS entry 2 has an unknown role; write role:key with role one of caregiver, viewer",
        SECRET,
        id="misordered-second",
    ),
    pytest.param(
        SECRET,
        "API_KEYS entry 1 must look like role:key with role one of caregiver, viewer",
        SECRET,
        id="no-role",
    ),
    pytest.param(
        "caregiver:tiny-k3y",
        "API_KEYS entry 1 has a key shorter than 16 characters; use a long random key, "
        "e.g. python -c 'import secrets; print(secrets.token_urlsafe(24))'",
        "tiny-k3y",
        id="short",
    ),
    pytest.param(
        "caregiver:x",
        "API_KEYS entry 1 has a key shorter than 16 characters; use a long random key, "
        "e.g. python -c 'import secrets; print(secrets.token_urlsafe(24))'",
        ":x",
        id="one-character",
    ),
    pytest.param(
        f"caregiver:{SECRET},viewer:{SECRET}",
        "API_KEYS entry 2 repeats the key of entry 1; every entry needs a key of its own",
        SECRET,
        id="shared-by-two-roles",
    ),
    pytest.param(
        f"viewer:good-viewer-key-4567,caregiver:{SECRET},caregiver:{SECRET}",
        "API_KEYS entry 3 repeats the key of entry 2; every entry needs a key of its own",
        SECRET,
        id="given-twice",
    ),
]


@pytest.mark.parametrize(("raw", "message", "secret"), REFUSED)
def test_parse_api_keys_names_position_and_rule_never_the_key(raw: str, message: str, secret: str) -> None:
    with pytest.raises(ValueError) as refused:
        parse_api_keys(raw)
    assert str(refused.value) == message
    assert secret not in str(refused.value) and secret not in repr(refused.value)


@pytest.mark.parametrize(("raw", "message", "secret"), REFUSED)
def test_settings_refuse_without_quoting_the_input(
    raw: str, message: str, secret: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("WHEELCHAIR_NAV_API_KEYS", raw)
    with pytest.raises(ValidationError) as refused:
        Settings()
    # str() of a ValidationError shows input_value=... unless the model hides it: a traceback would print it.
    assert message in str(refused.value)
    assert secret not in str(refused.value) and secret not in repr(refused.value)


@pytest.mark.parametrize(("raw", "message", "secret"), REFUSED)
def test_cli_prints_the_rule_not_the_key(
    raw: str, message: str, secret: str, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.setenv("WHEELCHAIR_NAV_API_KEYS", raw)
    with pytest.raises(SystemExit) as exited:
        cli.main(["migrate"])
    assert exited.value.code == 2
    output = capsys.readouterr()
    assert output.err == f"wheelchair-nav: bad setting WHEELCHAIR_NAV_API_KEYS: {message}\n"
    assert secret not in output.err and secret not in output.out


def test_misordered_key_is_not_on_the_console_scripts_output(tmp_path: Path) -> None:
    # The installed ``wheelchair-nav`` script end to end, as the issue reproduced it.
    script = shutil.which("wheelchair-nav", path=str(Path(sys.executable).parent))
    command = [script] if script else [sys.executable, "-m", "service.cli"]
    env = {name: value for name, value in os.environ.items() if not name.upper().startswith("WHEELCHAIR_NAV_")}
    env["WHEELCHAIR_NAV_API_KEYS"] = f"{SECRET}:caregiver"
    env["WHEELCHAIR_NAV_DATABASE_URL"] = f"sqlite:///{tmp_path / 'never-created.db'}"
    result = subprocess.run(
        [*command, "migrate"], env=env, cwd=tmp_path, capture_output=True, text=True, timeout=60, check=False
    )
    assert result.returncode == 2, result.stderr
    assert "API_KEYS entry 1 has an unknown role" in result.stderr
    assert SECRET not in result.stderr and SECRET not in result.stdout
    assert not (tmp_path / "never-created.db").exists()


def test_lowercase_variable_is_redacted_too(monkeypatch: pytest.MonkeyPatch) -> None:
    # pydantic-settings reads the variable case-insensitively; the CLI's safety net must look it up the same way.
    monkeypatch.setenv("wheelchair_nav_api_keys", f"{SECRET}:caregiver")
    assert SECRET in cli._api_key_fragments()


def test_cli_safety_net_hides_key_fragments_as_whole_tokens() -> None:
    # Should a future message ever quote a key, the CLI hides it without garbling words that merely contain it.
    message = f"entry 1 is {SECRET!r}, shorter than short"
    assert cli._redact(message, [SECRET, "short"]) == "entry 1 is '<hidden>', shorter than <hidden>"


def test_long_distinct_keys_are_accepted() -> None:
    keys = parse_api_keys(f" {GOOD} ,caregiver:second-caregiver-key,")  # spaces and empty entries are fine
    assert [key.role for key in keys] == [Role.CAREGIVER, Role.VIEWER, Role.CAREGIVER]
    exactly_minimum = "k" * MIN_API_KEY_LENGTH
    assert parse_api_keys(f"viewer:{exactly_minimum}")[0].secret == exactly_minimum
    with pytest.raises(ValueError, match="shorter than 16"):
        parse_api_keys(f"viewer:{exactly_minimum[1:]}")

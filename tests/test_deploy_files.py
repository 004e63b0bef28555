"""The deployment files say what the service needs: two replicas on PostgreSQL with health checks, keys
from an env file, systemd units that hand floors over on SIGTERM. `docker compose config` validates the
compose file when the docker client with its compose plugin is installed (CI machines may have it)."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import pytest
import yaml

DEPLOY = Path(__file__).resolve().parents[1] / "deploy"


def test_compose_runs_two_replicas_on_postgresql_with_health_checks() -> None:
    compose = yaml.safe_load((DEPLOY / "compose.yaml").read_text())
    services = compose["services"]
    assert set(services) == {"db", "service-a", "service-b"}
    assert services["db"]["image"].startswith("postgres:")
    assert "healthcheck" in services["db"]
    env_example = (DEPLOY / "cluster.env.example").read_text()
    assert "WHEELCHAIR_NAV_DATABASE_URL=postgresql+psycopg://" in env_example
    assert "WHEELCHAIR_NAV_API_KEYS=" in env_example
    for name in ("service-a", "service-b"):
        service = services[name]
        assert service["env_file"] == "cluster.env"  # keys from an env file, not in the compose file
        assert service["depends_on"]["db"]["condition"] == "service_healthy"
        assert "/healthz" in " ".join(service["healthcheck"]["test"])
        assert service["stop_signal"] == "SIGTERM" and service["stop_grace_period"] == "20s"
        assert "API_KEYS" not in str(service.get("environment", {}))
    assert services["service-a"]["ports"] != services["service-b"]["ports"]


def test_systemd_units_stop_with_sigterm_within_20_s() -> None:
    for unit in ("wheelchair-nav.service", "wheelchair-nav@.service"):
        text = (DEPLOY / unit).read_text()
        assert "KillSignal=SIGTERM" in text and "TimeoutStopSec=20" in text
        assert "ExecStart=/opt/wheelchair-nav/.venv/bin/wheelchair-nav serve" in text
    several = (DEPLOY / "wheelchair-nav@.service").read_text()
    assert "EnvironmentFile=/etc/wheelchair-nav/cluster.env" in several and "time-sync.target" in several


def _compose_available() -> bool:
    if shutil.which("docker") is None:
        return False
    return subprocess.run(["docker", "compose", "version"], capture_output=True).returncode == 0


@pytest.mark.skipif(not _compose_available(), reason="docker compose is not installed")
def test_docker_compose_config_validates(tmp_path: Path) -> None:
    deploy = tmp_path / "deploy"
    deploy.mkdir()
    shutil.copy(DEPLOY / "compose.yaml", deploy / "compose.yaml")
    shutil.copy(DEPLOY / "cluster.env.example", deploy / "cluster.env")
    (deploy / "db_password.txt").write_text("example")
    result = subprocess.run(["docker", "compose", "-f", str(deploy / "compose.yaml"), "config", "--quiet"],
                            capture_output=True, text=True, timeout=60)
    assert result.returncode == 0, result.stderr

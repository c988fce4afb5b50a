"""docker-compose.yml is accepted by `docker compose config` (or docker-compose v1) where a client exists."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _compose() -> list[str] | None:
    if shutil.which("docker"):
        probe = subprocess.run(["docker", "compose", "version"], capture_output=True, text=True)
        if probe.returncode == 0:
            return ["docker", "compose"]
    if shutil.which("docker-compose"):
        return ["docker-compose"]
    return None


@pytest.mark.skipif(_compose() is None, reason="no docker compose client on this machine")
def test_compose_config_accepts_the_file():
    out = subprocess.run([*_compose(), "-f", str(ROOT / "docker-compose.yml"), "config"],
                         capture_output=True, text=True, cwd=ROOT, timeout=60)
    assert out.returncode == 0, out.stderr
    text = out.stdout  # YAML, normalised (compose v1 and v2 both print it)
    assert "127.0.0.1" in text and "8000" in text
    assert "grindforce-data" in text and "/data" in text


def test_the_image_serves_what_compose_runs():
    """Without docker here, at least check the two files agree with each other and the package."""
    dockerfile = (ROOT / "Dockerfile").read_text()
    compose = (ROOT / "docker-compose.yml").read_text()
    assert "pip install -e ." in dockerfile  # editable: migrations/ and frontend/ are found beside the package
    for folder in ("backend", "migrations", "frontend"):
        assert f"COPY {folder} ./{folder}" in dockerfile
    assert '"127.0.0.1:8000:8000"' in compose and "grindforce-data:/data" in compose
    assert "sqlite:////data/grindforce.db" in compose


def test_the_compose_environment_is_valid_server_settings(monkeypatch):
    """Every GRINDFORCE_* variable the compose file sets is one the server accepts."""
    import yaml

    from grindforce.settings import load_settings

    compose = yaml.safe_load((ROOT / "docker-compose.yml").read_text())
    env = compose["services"]["grindforce"]["environment"]
    assert env and all(k.startswith("GRINDFORCE_") for k in env)
    for k, v in env.items():
        monkeypatch.setenv(k, str(v))
    s = load_settings()
    assert s.cell.kind == "simulated" and s.database_url == env["GRINDFORCE_DATABASE_URL"]

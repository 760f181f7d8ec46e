"""No Docker engine runs here: check what can be checked without one."""

from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]


def test_compose_file_is_valid_and_consistent():
    c = yaml.safe_load((ROOT / "docker" / "compose.yaml").read_text())
    assert {"daemon", "scheduler", "worker"} <= set(c["services"])
    for svc in c["services"].values():
        assert svc["build"]["dockerfile"] == "docker/Dockerfile"
        assert (ROOT / "docker" / svc["build"]["context"] / svc["build"]["dockerfile"]).exists()
    env = c["services"]["daemon"]["environment"]
    assert env["FLUXPROBE_DASK_SCHEDULER_ADDRESS"] == "tcp://scheduler:8786"


def test_dockerfile_copies_every_package_and_runs_the_daemon():
    text = (ROOT / "docker" / "Dockerfile").read_text()
    for pkg in ("fluxprobe", "probing", "storage", "drivers", "server", "client", "cli"):
        assert f"COPY {pkg} ./{pkg}" in text
        assert (ROOT / pkg / "__init__.py").exists()
    assert '"fluxprobe", "serve"' in text
    assert "/api/v1/health" in text


def test_settings_read_the_environment_names_compose_uses(monkeypatch, tmp_path):
    from fluxprobe.server.settings import Settings

    monkeypatch.setenv("FLUXPROBE_DASK_SCHEDULER_ADDRESS", "tcp://scheduler:8786")
    monkeypatch.setenv("FLUXPROBE_DATA_DIR", str(tmp_path))
    s = Settings()
    assert s.dask_scheduler_address == "tcp://scheduler:8786"
    assert Path(s.data_dir) == tmp_path

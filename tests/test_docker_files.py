"""No Docker engine runs here: check what can be checked without one."""

from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]


def test_compose_file_is_valid_and_consistent():
    c = yaml.safe_load((ROOT / "docker" / "compose.yaml").read_text())
    assert {"daemon", "scheduler", "worker"} <= set(c["services"])
    assert {"minio", "bucket"} <= set(c["services"])  # the object store, not a volume
    for svc in c["services"].values():
        if "build" not in svc:  # the object store's own images
            continue
        assert svc["build"]["dockerfile"] == "docker/Dockerfile"
        assert (ROOT / "docker" / svc["build"]["context"] / svc["build"]["dockerfile"]).exists()
    env = c["services"]["daemon"]["environment"]
    assert env["FLUXPROBE_DASK_SCHEDULER_ADDRESS"] == "tcp://scheduler:8786"
    # workers share nothing with the daemon but the network and the object store
    assert "volumes" not in c["services"]["worker"]
    mounts = [v.split(":")[0] for s in c["services"].values() for v in s.get("volumes", [])]
    assert mounts.count("daemon-data") == 1
    assert env["FLUXPROBE_JOB_STORE_URL"].startswith("s3://")
    # credentials only as references to the environment, the same for every service
    for svc in ("daemon", "worker"):
        e = c["services"][svc]["environment"]
        assert e["AWS_SECRET_ACCESS_KEY"].startswith("${FLUXPROBE_S3_SECRET:?")
    assert "--preload" in c["services"]["worker"]["command"]


def test_dockerfile_copies_every_package_and_runs_the_daemon():
    text = (ROOT / "docker" / "Dockerfile").read_text()
    for pkg in ("fluxprobe", "probing", "storage", "drivers", "server", "client", "cli"):
        assert f"COPY {pkg} ./{pkg}" in text
        assert (ROOT / pkg / "__init__.py").exists()
    assert '"fluxprobe", "serve"' in text
    assert "/api/v1/health" in text


def test_settings_read_the_environment_names_compose_uses(monkeypatch, tmp_path):
    from fluxprobe.server.settings import Settings

    c = yaml.safe_load((ROOT / "docker" / "compose.yaml").read_text())
    for k, v in c["services"]["daemon"]["environment"].items():
        if k.startswith("FLUXPROBE_"):
            monkeypatch.setenv(k, v)
    monkeypatch.setenv("FLUXPROBE_DATA_DIR", str(tmp_path))
    s = Settings()
    assert s.dask_scheduler_address == "tcp://scheduler:8786"
    assert s.job_store_url == "s3://fluxprobe/jobs"
    assert s.job_store_options == {"endpoint_url": "http://minio:9000"}
    assert Path(s.data_dir) == tmp_path

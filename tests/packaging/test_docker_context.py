"""The image, checked without a Docker engine (none runs here, and no container registry can be
reached for a base image: docs/deploy.md).

The wheel the image installs is built here from exactly the files ``docker build`` would send
(the checkout less ``.dockerignore``), the same way the Dockerfile's first stage builds it
(``pip wheel --no-deps .``); it must be the checkout's wheel file for file, and the daemon it
installs is started with the Dockerfile's own CMD and probed with its own HEALTHCHECK, from
outside the checkout. ``compose.yaml`` must agree with the image.
"""

from __future__ import annotations

import json
import shlex
import sys
from pathlib import Path

import pytest
import yaml

from tests.packaging import wheel_smoke as ws

ROOT = ws.ROOT
DOCKERFILE = ROOT / "docker" / "Dockerfile"


def instructions(path: Path = DOCKERFILE) -> list[tuple[str, str]]:
    """(INSTRUCTION, arguments) of a Dockerfile, continuation lines joined."""
    out, buf = [], ""
    for line in path.read_text().splitlines():
        if line.lstrip().startswith("#") and not buf:
            continue
        if line.lstrip().startswith("#"):
            continue
        buf += line.rstrip()
        if buf.endswith("\\"):
            buf = buf[:-1] + " "
            continue
        if buf.strip():
            word, _, rest = buf.strip().partition(" ")
            out.append((word.upper(), rest.strip()))
        buf = ""
    return out


def final_stage() -> list[tuple[str, str]]:
    ins = instructions()
    last = max(i for i, (w, _) in enumerate(ins) if w == "FROM")
    return ins[last:]


def image_env() -> dict[str, str]:
    return dict(kv.split("=", 1) for w, a in final_stage() if w == "ENV" for kv in shlex.split(a))


def exec_form(args: str) -> list[str]:
    assert args.startswith("["), f"not in exec form: {args}"
    return json.loads(args)


def test_the_image_installs_a_wheel_of_the_whole_context():
    """COPY sends the whole context (never a list of folders); Debian's PoCL is installed."""
    copies = [a for w, a in instructions() if w == "COPY"]
    for a in copies:
        parts = [p for p in a.split() if not p.startswith("--")]
        sources = parts[:-1]
        from_stage = any(p.startswith("--from=") for p in a.split())
        assert from_stage or sources == ["."] or all(Path(ROOT / s).is_file() for s in sources), (
            f"COPY {a}: the image copies the whole context (.dockerignore says what stays out)"
        )
    assert any(a.split()[-2:] == [".", "."] for a in copies), copies
    runs = " ".join(a for w, a in final_stage() if w == "RUN")
    for pkg in ("pocl-opencl-icd", "ocl-icd-libopencl1", "libusb-1.0-0", "tini"):
        assert pkg in runs.split(), pkg
    assert "pocl-binary-distribution" not in (ROOT / "pyproject.toml").read_text()
    base = {a.split()[0] for w, a in instructions() if w == "FROM"}
    assert base == {"python:3.11-slim-bookworm"}, base  # the Python and Debian CI tests


def test_dockerignore_keeps_out_only_what_no_build_needs():
    sent = set(ws.docker_context_files())
    assert {"pyproject.toml", "README.md", "MANIFEST.in", "requirements/ci.txt"} <= sent
    assert "fluxprobe/storage" in sent  # the room links are sent as links
    assert not [f for f in sent if f.startswith((".git/", ".venv/")) or "__pycache__" in f]
    # every file of the package's rooms that a clean clone holds is sent
    clone = ws.clone_files()
    rooms = ws.shipped_rooms(clone)
    needed = {f for f in clone if f.split("/", 1)[0] in rooms}
    assert needed - sent == set(), sorted(needed - sent)[:20]


@pytest.fixture(scope="module")
def docker_wheel(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("docker")
    ctx = ws.copy_files(ROOT, ws.docker_context_files(), tmp / "context")
    out = tmp / "wheels"
    p = ws.run(
        [sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "--wheel-dir", out, ctx],
        env=ws.clean_env(),
        cwd=tmp,
    )
    assert p.returncode == 0, p.stdout + p.stderr
    return next(out.glob("*.whl"))


def test_the_context_builds_the_checkouts_wheel(docker_wheel, dists):
    """File for file and hash for hash: what the smoke proves of one holds for the other."""
    got, want = ws.wheel_files(docker_wheel), ws.wheel_files(dists["wheel"])
    assert sorted(got) == sorted(want)
    assert {k: v for k, v in got.items() if v != want[k]} == {}


@pytest.mark.slow
def test_the_image_daemon_from_the_context_wheel(docker_wheel, tmp_path):
    """The smoke on the context's wheel, with the Dockerfile's CMD and HEALTHCHECK."""
    stage = final_stage()
    cmd = exec_form(next(a for w, a in stage if w == "CMD"))
    hc = next(a for w, a in stage if w == "HEALTHCHECK")
    hc = exec_form(hc[hc.index("CMD ") + 4 :])
    env = image_env()
    data, port = env["FLUXPROBE_DATA_DIR"], env["FLUXPROBE_PORT"]
    assert port in dict(stage)["EXPOSE"].split()
    # the container's own data dir and port become the test's; its 0.0.0.0 becomes loopback
    serve = [{data: "{data}", port: "{port}", "0.0.0.0": "127.0.0.1"}.get(a, a) for a in cmd]
    venv = ws.venv_with_wheel(tmp_path / "venv", docker_wheel, share_deps=True)
    work = tmp_path / "work"
    work.mkdir()
    # the wheel is the checkout's, file for file (above), whose full smoke is test_wheel's
    ws.smoke(
        venv,
        work,
        docker_wheel,
        serve_argv=serve,
        healthcheck=hc,
        port_in_image=port,
        steps=("import", "serve"),
    )
    # compose's services run these commands in the image
    compose = yaml.safe_load((ROOT / "docker" / "compose.yaml").read_text())
    for name, svc in compose["services"].items():
        if "build" not in svc:  # the object store's own images
            continue
        argv = svc.get("command", cmd)
        # the venv shares this environment's dependencies, so not their scripts: dask's by -m
        exe = (
            [venv / "bin" / "python", "-m", "dask"]
            if argv[0] == "dask"
            else [venv / "bin" / argv[0]]
        )
        p = ws.run([*exe, *argv[1:2], "--help"], env=ws.clean_env(), cwd=work)
        assert p.returncode == 0, (name, argv, p.stderr[-2000:])


def test_compose_file_is_valid_and_consistent():
    c = yaml.safe_load((ROOT / "docker" / "compose.yaml").read_text())
    assert {"daemon", "scheduler", "worker"} <= set(c["services"])
    assert {"minio", "bucket"} <= set(c["services"])  # the object store, not a shared volume
    stage = final_stage()
    env = image_env()
    volume = exec_form(dict(stage)["VOLUME"])
    ours = {k: v for k, v in c["services"].items() if "build" in v}
    assert set(ours) == {"daemon", "scheduler", "worker"}
    for svc in ours.values():
        assert svc["build"]["dockerfile"] == "docker/Dockerfile"
        assert (ROOT / "docker" / svc["build"]["context"]).resolve() == ROOT
    daemon = c["services"]["daemon"]
    for v in daemon.get("volumes", []):
        if v.startswith("daemon-data:"):
            assert v.split(":")[1] in volume, (v, volume)
    # workers share nothing with the daemon but the network and the object store
    assert "volumes" not in c["services"]["worker"]
    mounts = [v.split(":")[0] for s in c["services"].values() for v in s.get("volumes", [])]
    assert mounts.count("daemon-data") == 1
    denv = daemon["environment"]
    assert denv["FLUXPROBE_DASK_SCHEDULER_ADDRESS"] == "tcp://scheduler:8786"
    assert denv["FLUXPROBE_DATA_DIR"] == env["FLUXPROBE_DATA_DIR"]
    assert denv["FLUXPROBE_JOB_STORE_URL"].startswith("s3://")
    # credentials only as references to the environment, the same for every service
    for svc in ("daemon", "worker"):
        e = c["services"][svc]["environment"]
        assert e["AWS_SECRET_ACCESS_KEY"].startswith("${FLUXPROBE_S3_SECRET:?")
    assert "--preload" in c["services"]["worker"]["command"]
    published = {p.rsplit(":", 1)[1] for p in daemon["ports"]}
    assert published == {env["FLUXPROBE_PORT"]}
    assert all(
        p.startswith("127.0.0.1:") for s in c["services"].values() for p in s.get("ports", [])
    )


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


def test_dockerignore_rules_as_docker_reads_them(tmp_path):
    """The examples of Docker's own .dockerignore documentation."""
    (tmp_path / ".dockerignore").write_text(
        "# comment\n*/temp*\n*/*/temp*\ntemp?\n**/*.go\n*.md\n!README*.md\nREADME-secret.md\n"
    )
    files = [
        "a/temperature.txt", "a/b/temp.txt", "a/b/c/temp.txt", "tempa", "tempab",
        "x/y/z.go", "z.go", "notes.md", "README.md", "README-secret.md", "keep.txt",
    ]  # fmt: skip
    for f in files:
        (tmp_path / f).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / f).write_text("x")
    sent = set(ws.docker_context_files(tmp_path))
    assert sent == {".dockerignore", "a/b/c/temp.txt", "tempab", "README.md", "keep.txt"}

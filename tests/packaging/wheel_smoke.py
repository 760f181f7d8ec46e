"""Build the distributions the way a user or the Docker build does, and try the installed wheel.

Shared by ``test_wheel.py`` (the checkout's wheel and sdist), ``test_docker_context.py`` (the
wheel built from exactly what the Docker build context sends) and ``.ci/run``'s second
environment, which installs the wheel with today's newest releases of every dependency::

    python tests/packaging/wheel_smoke.py --newest

Everything runs from a directory outside the checkout, in a venv that holds the wheel and
nothing of the checkout: no editable finder, no ``PYTHONPATH``, ``python -I``.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
import zipfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]

#: top-level folders of the checkout that are not rooms of the package (never shipped)
NOT_SHIPPED = {"tests", "benchmarks", "docs", "docker", "scripts", "requirements", "build", "dist"}


# -- which files a build sees ------------------------------------------------------------------


def clone_files(root: Path = ROOT) -> list[str]:
    """What a fresh clone holds (tracked files, plus new files git does not ignore)."""
    out = subprocess.run(
        ["git", "ls-files", "-z", "--cached", "--others", "--exclude-standard"],
        cwd=root,
        capture_output=True,
        check=True,
    ).stdout.decode()
    return sorted({p for p in out.split("\0") if p and os.path.lexists(root / p)})


def _dockerignore_rules(root: Path) -> list[tuple[bool, re.Pattern]]:
    """(is_exception, regex) per line of ``.dockerignore``, in Docker's syntax.

    Docker cleans each pattern (no leading ``/``), matches it with Go's ``filepath.Match``
    (``*`` and ``?`` stop at ``/``) plus ``**`` for any number of folders, and a pattern that
    matches a folder excludes everything in it; the last matching line wins, ``!`` re-includes.
    """
    rules = []
    for line in (root / ".dockerignore").read_text().splitlines():
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        neg = line.startswith("!")
        pat = os.path.normpath(line[1:].strip() if neg else line).lstrip("/")
        rx, i = "", 0
        while i < len(pat):
            if pat.startswith("**/", i):
                rx, i = rx + "(?:.*/)?", i + 3
            elif pat.startswith("**", i):
                rx, i = rx + ".*", i + 2
            elif pat[i] == "*":
                rx, i = rx + "[^/]*", i + 1
            elif pat[i] == "?":
                rx, i = rx + "[^/]", i + 1
            elif pat[i] == "[":
                j = pat.index("]", i)
                rx, i = rx + pat[i : j + 1].replace("[!", "[^"), j + 1
            else:
                rx, i = rx + re.escape(pat[i]), i + 1
        rules.append((neg, re.compile(rx + "(?:/.*)?")))
    return rules


def docker_context_files(root: Path = ROOT) -> list[str]:
    """The files ``docker build`` sends from ``root``, after ``.dockerignore``."""
    rules = _dockerignore_rules(root)

    def excluded(rel: str) -> bool:
        out = False
        for neg, rx in rules:
            if rx.fullmatch(rel):
                out = not neg
        return out

    has_exceptions = any(neg for neg, _ in rules)
    files = []
    for dirpath, dirnames, filenames in os.walk(root):  # links are sent as links
        rel_dir = os.path.relpath(dirpath, root)
        rel_dir = "" if rel_dir == "." else rel_dir + "/"
        links = [d for d in dirnames if os.path.islink(os.path.join(dirpath, d))]
        # an excluded folder is still entered when a '!' line may re-include something in it
        dirnames[:] = [
            d for d in dirnames if d not in links and (has_exceptions or not excluded(rel_dir + d))
        ]
        files += [rel_dir + n for n in filenames + links if not excluded(rel_dir + n)]
    return sorted(files)


def copy_files(root: Path, rels: list[str], dest: Path) -> Path:
    """Copy ``rels`` (files and symlinks, kept as links) from ``root`` into ``dest``."""
    for rel in rels:
        src, dst = root / rel, dest / rel
        dst.parent.mkdir(parents=True, exist_ok=True)
        if src.is_symlink():
            os.symlink(os.readlink(src), dst)
        elif src.is_file():
            shutil.copy2(src, dst)
    return dest


# -- building and checking the distributions ---------------------------------------------------


def run(cmd, timeout=600, **kw) -> subprocess.CompletedProcess:
    return subprocess.run(
        [str(c) for c in cmd], capture_output=True, text=True, timeout=timeout, **kw
    )


def check(proc: subprocess.CompletedProcess, what: str) -> subprocess.CompletedProcess:
    if proc.returncode != 0:
        raise AssertionError(
            f"{what} failed (exit {proc.returncode}):\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}"
        )
    return proc


def build(src: Path, out: Path, sdist: bool = True) -> dict[str, Path]:
    """``python -m build`` in ``src``: the sdist and the wheel built from it, or a wheel alone."""
    cmd = [sys.executable, "-m", "build", "--outdir", out, src]
    if not sdist:
        cmd.insert(3, "--wheel")
    check(run(cmd, cwd=src), "python -m build")
    found = {"wheel": next(out.glob("*.whl"))}
    if sdist:
        found["sdist"] = next(out.glob("*.tar.gz"))
    return found


def wheel_files(wheel: Path) -> dict[str, str]:
    """Path → sha256 (from RECORD) of every file the wheel installs."""
    with zipfile.ZipFile(wheel) as z:
        record = next(n for n in z.namelist() if n.endswith(".dist-info/RECORD"))
        rows = [ln.split(",") for ln in z.read(record).decode().splitlines() if ln]
    return {r[0]: r[1] for r in rows if not r[0].endswith("RECORD")}


def wheel_modules(wheel: Path) -> list[str]:
    """Every importable module of ``fluxprobe`` the wheel holds (``__main__`` excepted; .py
    files in a folder without ``__init__.py`` are data, e.g. the galvo firmware)."""
    mods = []
    files = wheel_files(wheel)
    packages = {n.rsplit("/", 1)[0] for n in files if n.endswith("/__init__.py")}
    for name in files:
        if name.startswith("fluxprobe/") and name.endswith(".py"):
            if name.rsplit("/", 1)[0] not in packages:
                continue
            parts = name[:-3].split("/")
            if parts[-1] == "__main__":
                continue
            if parts[-1] == "__init__":
                parts = parts[:-1]
            mods.append(".".join(parts))
    return sorted(mods)


def shipped_rooms(files: list[str]) -> dict[str, str]:
    """Checkout folder → where the wheel holds it: the root package, every top-level folder of
    ``files`` that holds .py files (but those in ``NOT_SHIPPED``), and the console's ``web/``."""
    tops = {f.split("/", 1)[0] for f in files if "/" in f and f.endswith(".py")} | {"web"}
    rooms = {t: f"fluxprobe/{t}" for t in sorted(tops - NOT_SHIPPED - {"fluxprobe"})}
    return {"fluxprobe": "fluxprobe", **rooms}


# -- a venv that holds the wheel --------------------------------------------------------------


def clean_env(**extra) -> dict[str, str]:
    """The environment without anything that could point back into the checkout."""
    env = {k: v for k, v in os.environ.items() if not k.startswith(("PYTHON", "VIRTUAL_ENV"))}
    env.pop("PIP_REQUIRE_VIRTUALENV", None)
    return {**env, "MPLBACKEND": "Agg", **extra}


def venv_with_wheel(venv: Path, wheel: Path, share_deps: bool, python: str | None = None):
    """A fresh venv holding ``wheel``.

    ``share_deps``: the dependencies are this test environment's, reached through a ``.pth``
    written after the wheel is installed (pip never sees them, so it cannot touch them, and a
    ``.pth`` line only adds a folder: the checkout's editable finder there never runs).
    Otherwise pip resolves and installs the wheel's dependencies: today's newest releases.
    """
    py = python or sys.executable
    if share_deps:
        check(run([py, "-m", "venv", "--without-pip", venv]), "venv")
        vpy = venv / "bin" / "python"
        check(
            run(
                [sys.executable, "-m", "pip", "--python", vpy, "install", "-q", "--no-deps", wheel],
                env=clean_env(),
            ),
            "pip install --no-deps WHEEL",
        )
        import sysconfig

        site = Path(
            run(
                [vpy, "-I", "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"]
            ).stdout.strip()
        )
        here = {sysconfig.get_paths()["purelib"], sysconfig.get_paths()["platlib"]}
        (site / "_test_env_deps.pth").write_text("\n".join(sorted(here)) + "\n")
    else:
        check(run([py, "-m", "venv", venv]), "venv")
        check(
            run(
                [venv / "bin" / "python", "-m", "pip", "install", "-q", wheel],
                env=clean_env(),
                timeout=900,
            ),
            "pip install WHEEL (newest releases)",
        )
    return venv


# -- the smoke --------------------------------------------------------------------------------

_IMPORT_ALL = r"""
import importlib, json, os, sys
mods, prefix = json.loads(sys.argv[1]), os.path.realpath(sys.prefix)
bad = []
for m in mods:
    try:
        f = importlib.import_module(m).__file__
    except Exception as e:
        bad.append(f"{m}: {type(e).__name__}: {e}")
        continue
    if not os.path.realpath(f).startswith(prefix + os.sep):
        bad.append(f"{m}: imported from {f}, outside the venv {prefix}")
print(json.dumps(bad))
"""


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _get(url: str, token: str | None = None, timeout: float = 5.0):
    import urllib.request

    req = urllib.request.Request(url)
    if token:
        req.add_header("Authorization", f"Bearer {token}")
    with urllib.request.urlopen(req, timeout=timeout) as r:
        return r.status, r.headers.get("content-type", ""), r.read()


STEPS = ("import", "scan_image_render", "serve")


def smoke(
    venv: Path,
    work: Path,
    wheel: Path,
    serve_argv: list[str] | None = None,
    healthcheck: list[str] | None = None,
    port_in_image: str = "8765",
    steps: tuple[str, ...] = STEPS,
    log=print,
) -> dict[str, float]:
    """Imports, scan → image → render, serve: the installed wheel from ``work``.

    ``serve_argv``: the daemon's command line (the Dockerfile's CMD, with its data dir and port
    put in as ``{data}`` and ``{port}``); ``healthcheck``: the image's HEALTHCHECK command,
    run against it (its ``port_in_image`` becomes the daemon's); ``steps``: which of
    ``STEPS`` to run. Returns the seconds each step took.
    """
    assert ROOT not in work.resolve().parents and work.resolve() != ROOT
    bin_ = venv / "bin"
    env = clean_env(FLUXPROBE_LAB_SCENE="tones", FLUXPROBE_SIM_PACED="false")
    times = {}

    def cli(*args, timeout=300):
        return check(
            run([bin_ / "fluxprobe", *args], cwd=work, env=env, timeout=timeout),
            "fluxprobe " + " ".join(map(str, args)),
        )

    if "import" in steps:
        t = time.monotonic()
        mods = wheel_modules(wheel)
        p = check(
            run([bin_ / "python", "-I", "-c", _IMPORT_ALL, json.dumps(mods)], cwd=work, env=env),
            "importing every module",
        )
        bad = json.loads(p.stdout.strip().splitlines()[-1])
        assert not bad, "modules of the wheel that do not import from it:\n" + "\n".join(bad)
        assert len(mods) > 100, mods
        times["import"] = time.monotonic() - t
        log(f"  imported {len(mods)} modules from the wheel ({times['import']:.1f} s)")

    if "scan_image_render" in steps:
        t = time.monotonic()
        cli("scan", "--nx", "4", "--ny", "3", "--dwell", "0.02", "--fast", "-q", "-o", "s.zarr")
        out = cli("image", "s.zarr", "-o", "i.zarr", "--fundamentals", "20e6,108").stdout
        assert "4x3 pixels" in out, out
        cli("render", "i.zarr", "--fps", "1e3", "--frames", "3", "-o", "f.npy")
        cli("render", "i.zarr", "--fps", "1e3", "--frames", "2", "-o", "f.gif")
        check(
            run(
                [
                    bin_ / "python",
                    "-I",
                    "-c",
                    "import numpy; a = numpy.load('f.npy'); assert a.shape == (3, 3, 4), a.shape; "
                    "assert numpy.isfinite(a).all() and a.mean() > 0",
                ],
                cwd=work,
                env=env,
            ),
            "reading the rendered frames",
        )
        assert (work / "f.gif").stat().st_size > 100
        times["scan_image_render"] = time.monotonic() - t
        log(f"  scan -> image -> render ({times['scan_image_render']:.1f} s)")

    if "serve" in steps:
        t = time.monotonic()
        data, port = work / "daemon-data", free_port()
        data.mkdir()
        token = cli("token", "create", "--role", "admin", "--name", "smoke", "--data-dir", data)
        secret = token.stdout.strip().split()[-1]
        argv = serve_argv or ["fluxprobe", "serve", "--data-dir", "{data}", "--port", "{port}"]
        argv = [a.replace("{data}", str(data)).replace("{port}", str(port)) for a in argv]
        assert argv[0] == "fluxprobe", argv
        logf = open(work / "daemon.log", "w")
        proc = subprocess.Popen(
            [str(bin_ / "fluxprobe"), *argv[1:]],
            cwd=work,
            env=env,
            stdout=logf,
            stderr=subprocess.STDOUT,
        )
        base = f"http://127.0.0.1:{port}"
        try:
            deadline = time.monotonic() + 120
            while True:
                if proc.poll() is not None:
                    raise AssertionError(
                        f"fluxprobe serve exited with {proc.returncode}:\n"
                        + (work / "daemon.log").read_text()[-3000:]
                    )
                try:
                    status, _, body = _get(base + "/api/v1/health", timeout=2)
                    health = json.loads(body)
                    if status == 200 and health["devices"].get("worker") == "ready":
                        break
                except OSError:
                    pass
                if time.monotonic() > deadline:
                    raise AssertionError(
                        "the daemon did not come up in 120 s:\n"
                        + (work / "daemon.log").read_text()[-3000:]
                    )
                time.sleep(0.2)
            status, ctype, body = _get(base + "/")
            assert status == 200 and ctype.startswith("text/html"), (status, ctype)
            assert b"<html" in body.lower() and b"/web/" in body, body[:300]
            for asset in re.findall(rb'(?:src|href)="(/web/[^"]+)"', body):
                assert _get(base + asset.decode())[0] == 200, asset
            status, _, body = _get(base + "/api/v1/whoami", token=secret)
            assert status == 200 and json.loads(body)["role"] == "admin", body
            if healthcheck:
                hc = [a.replace(f":{port_in_image}/", f":{port}/") for a in healthcheck]
                assert hc[0] == "python", hc
                check(
                    run([bin_ / "python", *hc[1:]], cwd=work, env=env, timeout=30),
                    "the image's HEALTHCHECK",
                )
        finally:
            if proc.poll() is None:
                proc.send_signal(signal.SIGTERM)
                try:
                    proc.wait(60)
                except subprocess.TimeoutExpired:
                    proc.kill()
                    proc.wait()
            logf.close()
        log_text = (work / "daemon.log").read_text()
        # uvicorn re-raises SIGTERM once it has shut down
        assert proc.returncode in (0, -signal.SIGTERM), (proc.returncode, log_text[-3000:])
        assert "daemon stopped cleanly" in log_text, log_text[-3000:]
        times["serve"] = time.monotonic() - t
        log(f"  serve: health, console, whoami, SIGTERM ({times['serve']:.1f} s)")

    return times


# -- the second environment: today's newest releases -----------------------------------------


def _lock_pins(lock: Path) -> dict[str, str]:
    pins = {}
    for line in lock.read_text().splitlines():
        m = re.match(r"^([A-Za-z0-9_.\-]+)==([^\s;]+)", line)
        if m:
            pins[re.sub(r"[-_.]+", "-", m.group(1)).lower()] = m.group(2)
    return pins


def newest(python: str | None) -> int:
    """Build the wheel from a clean copy, install it with the newest releases, smoke it."""
    t0 = time.monotonic()
    with tempfile.TemporaryDirectory(prefix="fluxprobe-newest-") as tmp:
        tmp = Path(tmp)
        src = copy_files(ROOT, clone_files(), tmp / "src")
        wheel = build(src, tmp / "dist", sdist=False)["wheel"]
        venv = venv_with_wheel(tmp / "venv", wheel, share_deps=False, python=python)
        freeze = run(
            [venv / "bin" / "python", "-m", "pip", "freeze", "--exclude-editable"], env=clean_env()
        ).stdout
        got = _lock_pins_text(freeze)
        pins = _lock_pins(ROOT / "requirements" / "ci.txt")
        moved = [
            f"{k} {pins[k]} -> {v}" for k, v in sorted(got.items()) if k in pins and pins[k] != v
        ]
        ver = run([venv / "bin" / "python", "-c", "import sys; print(sys.version.split()[0])"])
        print(
            f"newest releases on Python {ver.stdout.strip()}: {len(got)} packages, "
            f"{len(moved)} newer than requirements/ci.txt" + ("".join(f"\n  {m}" for m in moved))
        )
        work = tmp / "work"
        work.mkdir()
        try:
            smoke(venv, work, wheel)
        except AssertionError as e:
            print(
                f"\nFAILED: the wheel with today's newest releases breaks:\n{e}\n"
                "A new release above broke it: fix the code, or bound that dependency in "
                "pyproject.toml with a comment saying what broke (scripts/relock.sh)",
                file=sys.stderr,
            )
            return 1
    print(f"newest releases: wheel smoke passed ({time.monotonic() - t0:.0f} s)")
    return 0


def _lock_pins_text(freeze: str) -> dict[str, str]:
    out = {}
    for line in freeze.splitlines():
        if "==" in line:
            name, ver = line.split("==", 1)
            out[re.sub(r"[-_.]+", "-", name).lower()] = ver.strip()
    return out


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument(
        "--newest",
        action="store_true",
        required=True,
        help="install the wheel with today's newest releases and smoke it",
    )
    ap.add_argument("--python", default=None, help="interpreter of the venv (default this one)")
    a = ap.parse_args()
    sys.exit(newest(a.python))

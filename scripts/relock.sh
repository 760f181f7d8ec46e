#!/usr/bin/env bash
# Re-resolve requirements/ci.txt (the pins .ci/run installs and the image is built with) to
# today's releases, install them, and run the whole suite on them.
#   scripts/relock.sh            re-resolve, install into .venv, lint, run the tests
#   scripts/relock.sh --no-test  re-resolve only
# Commit requirements/ci.txt when the suite passes; when a new release breaks something,
# fix the code or bound that dependency in pyproject.toml with a comment saying what broke.
set -euo pipefail
cd "$(dirname "$0")/.."
[ -x .venv/bin/python ] || python3 -m venv .venv
.venv/bin/pip install -q --disable-pip-version-check 'uv>=0.5'
.venv/bin/uv pip compile pyproject.toml --extra test --extra docs --extra cluster --upgrade --quiet \
    --python-version 3.11 --python-platform x86_64-unknown-linux-gnu \
    --custom-compile-command scripts/relock.sh -o requirements/ci.txt
git --no-pager diff --stat -- requirements/ci.txt || true
[ "${1:-}" = "--no-test" ] && exit 0
# the same steps as .ci/run, in the same order
.venv/bin/pip install -q --disable-pip-version-check -r requirements/ci.txt
.venv/bin/pip install -q --disable-pip-version-check --no-deps -e .
.venv/bin/ruff check .
.venv/bin/ruff format --check .
NO_MKDOCS_2_WARNING=1 .venv/bin/mkdocs build --strict
.venv/bin/python -m pytest -q

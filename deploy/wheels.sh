#!/usr/bin/env bash
# Prepare the Python wheels of bftslam's dependencies on the host, in deploy/wheels/, so that
# `docker build` installs them offline (containers need no network; this machine's PyPI access
# is enough). Skipped when the wheels already match pyproject.toml's dependencies.
#
#   deploy/wheels.sh [PYTHON]     # a Python 3.11 with pip; default .venv/bin/python
#
# BFTSLAM_WHEELS_DIR: the folder (default deploy/wheels; inside the build context).
set -euo pipefail
cd "$(dirname "$0")/.."

python=${1:-.venv/bin/python}
out=${BFTSLAM_WHEELS_DIR:-deploy/wheels}
"$python" -c 'import sys; sys.exit(sys.version_info[:2] != (3, 11))' \
    || { echo "wheels: error: $python is not Python 3.11 (the image's Python)" >&2; exit 2; }

# Dependencies straight from pyproject.toml, plus the build backend that builds bftslam in
# the image (pyproject's build-system requirements).
requirements=$("$python" - <<'PY'
import tomllib
with open("pyproject.toml", "rb") as f:
    project = tomllib.load(f)
print("\n".join([*project["build-system"]["requires"], *project["project"]["dependencies"]]))
PY
)
# The stamp names what the wheels were made for: the requirements, this Python's tags, the arch.
stamp=$(printf '%s\n%s\n' "$requirements" "$("$python" -c 'import sys, platform; print(sys.implementation.cache_tag, platform.machine())')" | sha256sum | cut -c1-16)
if [[ -f "$out/.stamp" && "$(cat "$out/.stamp")" == "$stamp" ]]; then
    echo "wheels: $out is up to date ($(ls "$out"/*.whl | wc -l) wheels)" >&2
    exit 0
fi
mkdir -p "$out"
rm -f "$out"/*.whl "$out/requirements.txt" "$out/.stamp"
echo "$requirements" >"$out/requirements.txt"
start=$SECONDS
# Binary wheels only: a wheel compiled here could link against host libraries the image lacks.
"$python" -m pip wheel -q --only-binary=:all: --wheel-dir "$out" -r "$out/requirements.txt"
echo "$stamp" >"$out/.stamp"
echo "wheels: $(ls "$out"/*.whl | wc -l) wheels in $out ($(du -sh "$out" | cut -f1), $((SECONDS - start)) s)" >&2

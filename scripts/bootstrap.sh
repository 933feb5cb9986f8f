#!/usr/bin/env bash
# Create (or refresh) the virtual environment .venv in the checkout and install
# sphstereo_ros into it. Idempotent: a second run only checks a stamp.
# Usage: scripts/bootstrap.sh    (prints nothing but progress; exit 1 on failure)
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
venv="$root/.venv"
py="${PYTHON:-python3}"

# Dependencies are reinstalled when requirements.txt changes; the package itself
# (a plain, non-editable install, so that data files land in share/ as under
# colcon) whenever any of its files changes.
deps_stamp() { sha256sum "$root/requirements.txt" | cut -d' ' -f1; }
pkg_stamp() {
  (cd "$root" && find setup.py setup.cfg package.xml resource config launch sphstereo_ros \
     -type f ! -name '*.pyc' -print0 | sort -z | xargs -0 sha256sum) | sha256sum | cut -d' ' -f1
}

if [ ! -x "$venv/bin/python" ]; then
  echo "[bootstrap] creating $venv"
  "$py" -m venv "$venv"
fi
want="$(deps_stamp)"
if [ "$want" != "$(cat "$venv/.deps-stamp" 2>/dev/null || true)" ]; then
  echo "[bootstrap] installing dependencies into .venv (the first run takes a few minutes)"
  "$venv/bin/python" -m pip install --quiet --upgrade pip
  "$venv/bin/python" -m pip install --quiet -r "$root/requirements.txt"
  echo "$want" > "$venv/.deps-stamp"
  rm -f "$venv/.pkg-stamp"
fi
want="$(pkg_stamp)"
marker="$venv/share/ament_index/resource_index/packages/sphstereo_ros"
if [ "$want" != "$(cat "$venv/.pkg-stamp" 2>/dev/null || true)" ] || [ ! -f "$marker" ]; then
  echo "[bootstrap] installing sphstereo_ros into .venv"
  "$venv/bin/python" -m pip install --quiet --no-deps --no-build-isolation "$root"
  rm -rf "$root/build" "$root"/*.egg-info
  # pip puts console scripts in bin/; `ros2 run` looks in lib/<package>/ (as
  # colcon installs them through setup.cfg).
  mkdir -p "$venv/lib/sphstereo_ros"
  for exe in disparity_node managed_disparity_node sim_node sphstereo; do
    ln -sf "../../bin/$exe" "$venv/lib/sphstereo_ros/$exe"
  done
  echo "$want" > "$venv/.pkg-stamp"
fi

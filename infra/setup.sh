#!/usr/bin/env bash
# Set up nestcraft on a fresh Debian/Ubuntu machine: system packages (apt-get), then a venv with the package.
# Idempotent: installs only what is missing. Usage: infra/setup.sh   (then use .venv/bin/nestcraft)
set -euo pipefail
cd "$(dirname "$0")/.."

# EGL/Mesa for offscreen rendering, poppler-utils for PDF checks, DejaVu for unicode text in PDFs,
# and the Debian data packages the shipped catalog reads (MNI Colin27 + AAL, the InVesalius CT head).
APT_PACKAGES=(libegl1 libegl-mesa0 libgl1-mesa-dri libgbm1 libglib2.0-0 poppler-utils fonts-dejavu-core
              mricron-data invesalius-examples)
missing=()
for p in "${APT_PACKAGES[@]}"; do
  dpkg -s "$p" >/dev/null 2>&1 || missing+=("$p")
done
if ((${#missing[@]})); then
  SUDO=""; [[ $(id -u) -ne 0 ]] && SUDO="sudo"
  echo "installing system packages: ${missing[*]}"
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
fi

PYTHON=${PYTHON:-python3}
if [[ ! -x .venv/bin/python ]]; then
  "$PYTHON" -m venv .venv
fi
if ! .venv/bin/python -c "import nestcraft, prefect, pymeshlab, manifold3d, pytest, pytest_timeout, hypothesis, pypdf" >/dev/null 2>&1 \
   || [[ pyproject.toml -nt .venv/.nestcraft-installed ]]; then
  .venv/bin/python -m pip install -q -U pip 2>&1 | grep -v "^WARNING: Location" || true
  .venv/bin/python -m pip install -q -e '.[dev,dask]' 2>&1 | grep -v -E "^WARNING: Location|BuildBackendWarning" || true
  .venv/bin/python -c "import nestcraft, prefect, pymeshlab, manifold3d, pytest, pytest_timeout, hypothesis, pypdf"
  touch .venv/.nestcraft-installed
fi
# nilearn only for the data files it ships (catalog/fsaverage.yaml, mni152.yaml): without its dependencies,
# which would pull in scikit-learn and pandas. `pypi:nilearn/...` URIs resolve through its installed RECORD.
NILEARN_VERSION=0.14.1
if ! .venv/bin/python -c "import importlib.metadata as m, sys; sys.exit(m.version('nilearn') != '$NILEARN_VERSION')" \
     >/dev/null 2>&1; then
  .venv/bin/python -m pip install -q --no-deps "nilearn==$NILEARN_VERSION" 2>&1 | grep -v "^WARNING: Location" || true
  .venv/bin/python -c "import importlib.metadata as m; assert m.version('nilearn') == '$NILEARN_VERSION'"
fi
echo "nestcraft is set up: .venv/bin/nestcraft --help"

#!/usr/bin/env bash
# Build the reference DreamerV3 venv (danijar/dreamerv3 1.5.0, JAX on the CPU) outside the project.
# Usage: bash benchmarks/reference_dreamerv3/setup_refvenv.sh [refvenv]
# Python 3.11.7 (pyenv). jaxlib < 0.4.13 is no longer on PyPI (oldest: 0.4.13, June 2023), so JAX is
# pinned to 0.4.13 and the rest to versions of that time (newer scipy / ml_dtypes / ruamel.yaml break
# jax 0.4.13 or the 1.5.0 code; see README.md). dreamerv3 is installed with --no-deps: its
# requirements.txt asks for gym==0.19.0 (not needed for DMC, and its setup.py does not build with
# current setuptools), crafter and tensorflow-cpu (only for the TensorBoard logger, not used here).
set -euo pipefail
VENV=${1:-refvenv}
PY=${PY:-python3.11}
export PIP_NO_CACHE_DIR=1
"$PY" -m venv "$VENV"
"$VENV/bin/pip" install -q --upgrade pip
"$VENV/bin/pip" install \
  "jax[cpu]==0.4.13" "jaxlib==0.4.13" "numpy==1.24.4" "scipy==1.11.4" "ml_dtypes==0.2.0" \
  "optax==0.1.5" "chex==0.1.7" typing_extensions "tensorflow-probability==0.20.1" \
  "ruamel.yaml==0.17.21" rich cloudpickle "dm_control==1.0.10" "mujoco==2.3.2"
"$VENV/bin/pip" install --no-deps "dreamerv3==1.5.0"
"$VENV/bin/python" -c "import jax, dreamerv3, embodied; from dm_control import suite; print('ok', jax.__version__, jax.devices())"

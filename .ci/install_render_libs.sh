#!/usr/bin/env bash
# Installs the system libraries that headless MuJoCo rendering needs on a machine
# without a display or GPU driver (Mesa software rendering, llvmpipe):
#   MUJOCO_GL=egl    -> libegl1 (GLVND EGL loader), libegl-mesa0 (Mesa EGL vendor),
#                       libgbm1 (surfaceless/GBM platform), libgl1-mesa-dri (llvmpipe driver),
#                       libopengl0 (GLVND OpenGL, used by PyOpenGL)
#   MUJOCO_GL=osmesa -> libosmesa6
# Idempotent (skips packages already installed), non-interactive, works as root or through sudo.
set -euo pipefail

PKGS=(libegl1 libegl-mesa0 libgbm1 libgl1-mesa-dri libopengl0 libosmesa6)

missing=()
for p in "${PKGS[@]}"; do
  if ! dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed"; then
    missing+=("$p")
  fi
done

if [ ${#missing[@]} -eq 0 ]; then
  echo "install_render_libs: all present (${PKGS[*]})"
  exit 0
fi

if [ "$(id -u)" -eq 0 ]; then
  SUDO=()
elif command -v sudo >/dev/null 2>&1; then
  SUDO=(sudo -n)
else
  echo "install_render_libs: need root or sudo to install: ${missing[*]}" >&2
  exit 1
fi

export DEBIAN_FRONTEND=noninteractive
echo "install_render_libs: installing ${missing[*]}"
# ${SUDO[@]+...}: an empty array is "unbound" under set -u in bash < 4.4
${SUDO[@]+"${SUDO[@]}"} env DEBIAN_FRONTEND=noninteractive apt-get update -qq
${SUDO[@]+"${SUDO[@]}"} env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends "${missing[@]}"
# Drop the downloaded .deb files: the disk may be nearly full and the test install is large.
${SUDO[@]+"${SUDO[@]}"} apt-get clean

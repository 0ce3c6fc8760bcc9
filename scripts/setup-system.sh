#!/usr/bin/env bash
# Installs the Debian packages roadpred needs, only those that are missing.
# Idempotent: with everything present it runs no apt command at all.
set -euo pipefail
# Headless OpenGL for the NIR renderer (EGL on Mesa's llvmpipe software rasterizer).
PKGS=(libegl1 libegl-mesa0 libgl1-mesa-dri libgbm1)
missing=()
for p in "${PKGS[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
[ ${#missing[@]} -eq 0 ] && exit 0
echo "setup: installing Debian packages: ${missing[*]}"
SUDO=""
if [ "$(id -u)" -ne 0 ]; then
  if command -v sudo >/dev/null 2>&1; then SUDO="sudo"; else
    echo "setup: need root to install ${missing[*]} (apt-get install ${missing[*]})" >&2; exit 1
  fi
fi
export DEBIAN_FRONTEND=noninteractive
$SUDO apt-get update -qq
$SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}"

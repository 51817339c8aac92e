#!/usr/bin/env bash
# Makes sure a headless OpenGL platform (EGL through Mesa's llvmpipe) is available for pyrender.
# Installs Debian's packages when they are missing and we are root; otherwise says what to install.
set -euo pipefail
pkgs="libegl1 libegl-mesa0 libgl1-mesa-dri libgles2 libgl1"
missing=""
for p in $pkgs; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing="$missing $p"
done
[ -z "$missing" ] && exit 0
if ! command -v apt-get >/dev/null 2>&1; then
  echo "tripose: headless OpenGL libraries missing ($missing) and no apt-get here." >&2
  echo "Install EGL + Mesa (llvmpipe) or OSMesa for your system, then rerun." >&2
  exit 1
fi
if [ "$(id -u)" != "0" ]; then
  echo "tripose: headless OpenGL libraries missing:$missing" >&2
  echo "Run: sudo apt-get install -y$missing" >&2
  exit 1
fi
echo "tripose: installing headless OpenGL libraries:$missing"
export DEBIAN_FRONTEND=noninteractive
apt-get update -qq
apt-get install -y -qq --no-install-recommends $missing >/dev/null

#!/usr/bin/env bash
# System libraries the offscreen renderer needs: OpenGL through EGL (Mesa's llvmpipe renders
# on the CPU, no display or GPU). Installs them with apt-get when running as root on Debian or
# Ubuntu; otherwise says what to install.
set -euo pipefail
PKGS="libegl1 libegl-mesa0 libgl1-mesa-dri libgbm1"
if ldconfig -p 2>/dev/null | grep -q "libEGL_mesa.so.0" \
    && ls /usr/lib/*/dri/swrast_dri.so >/dev/null 2>&1; then
    exit 0
fi
if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then
    echo "installing $PKGS for offscreen rendering" >&2
    apt-get update -qq
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq $PKGS >/dev/null
else
    echo "warning: offscreen rendering needs Mesa EGL; install: $PKGS" >&2
fi

#!/usr/bin/env bash
# System libraries the simulators need for headless software rendering on Debian 12:
#   MuJoCo (robosuite): EGL / OSMesa from Mesa.
#   SAPIEN (ManiSkill3): Vulkan with Mesa >= 25 lavapipe; bookworm's own Mesa 22 is
#   rejected by SAPIEN, so mesa-vulkan-drivers comes from bookworm-backports.
# Idempotent: when everything is present it only runs dpkg-query and exits.
set -euo pipefail

SUDO=""
if [ "$(id -u)" != "0" ]; then
  if command -v sudo >/dev/null 2>&1; then SUDO="sudo"; else
    echo "install_system_packages: not root and no sudo; install these by hand: $*" >&2; exit 1
  fi
fi

GL_PACKAGES=(libegl1 libegl-mesa0 libgl1-mesa-dri libosmesa6 libglvnd0)
VULKAN_PACKAGES=(libvulkan1 mesa-vulkan-drivers)

installed() { dpkg-query -W -f='${Status}' "$1" 2>/dev/null | grep -q "install ok installed"; }
mesa_vulkan_ok() {
  installed mesa-vulkan-drivers || return 1
  local v; v=$(dpkg-query -W -f='${Version}' mesa-vulkan-drivers)
  dpkg --compare-versions "$v" ge 25
}

missing=()
for p in "${GL_PACKAGES[@]}" libvulkan1; do installed "$p" || missing+=("$p"); done
if [ ${#missing[@]} -eq 0 ] && mesa_vulkan_ok; then
  exit 0
fi

if ! command -v apt-get >/dev/null 2>&1; then
  echo "install_system_packages: apt-get not found; this script targets Debian 12. Needed: ${GL_PACKAGES[*]} ${VULKAN_PACKAGES[*]} (Mesa >= 25)" >&2
  exit 1
fi

codename=$(. /etc/os-release && echo "${VERSION_CODENAME:-}")
backports="${codename}-backports"
if [ "$codename" = "bookworm" ] && ! grep -rqs "bookworm-backports" /etc/apt/sources.list /etc/apt/sources.list.d/; then
  echo "Adding Debian bookworm-backports (for Mesa >= 25 Vulkan)"
  $SUDO tee /etc/apt/sources.list.d/bookworm-backports.sources >/dev/null <<SRC
Types: deb
URIs: http://deb.debian.org/debian
Suites: bookworm-backports
Components: main
Signed-By: /usr/share/keyrings/debian-archive-keyring.gpg
SRC
fi

export DEBIAN_FRONTEND=noninteractive
$SUDO apt-get update -qq
if [ ${#missing[@]} -gt 0 ]; then
  $SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}"
fi
if ! mesa_vulkan_ok; then
  if [ "$codename" = "bookworm" ]; then
    $SUDO apt-get install -y -qq --no-install-recommends -t "$backports" "${VULKAN_PACKAGES[@]}"
  else
    $SUDO apt-get install -y -qq --no-install-recommends "${VULKAN_PACKAGES[@]}"
  fi
fi
mesa_vulkan_ok || { echo "install_system_packages: mesa-vulkan-drivers >= 25 could not be installed" >&2; exit 1; }

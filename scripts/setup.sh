#!/usr/bin/env bash
# One-command set-up on a fresh Debian machine: a Vulkan driver SAPIEN can render with,
# a virtual environment in .venv/, and the package with its dev extras.
# Idempotent: a second run checks and returns in seconds.
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT=$(pwd)
VENV="$ROOT/.venv"
PYTHON=${PYTHON:-python3}

log() { echo "[setup] $*"; }
as_root() { if [ "$(id -u)" -eq 0 ]; then "$@"; else sudo "$@"; fi; }

version_ge() { [ "$(printf '%s\n%s\n' "$2" "$1" | sort -V | head -n1)" = "$2" ]; }

mesa_version() {
    dpkg-query -W -f='${Version}' mesa-vulkan-drivers 2>/dev/null | sed -E 's/^[0-9]+://; s/[-+~].*//' || true
}

# Old lavapipe (Mesa < 24.3) is listed by Vulkan but SAPIEN cannot use it (see shared FACTS).
install_vulkan_driver() {
    if command -v nvidia-smi >/dev/null 2>&1 && nvidia-smi >/dev/null 2>&1; then
        log "NVIDIA driver found: using it for Vulkan"
        return
    fi
    local have
    have=$(mesa_version)
    if [ -n "$have" ] && version_ge "$have" "24.3"; then
        log "Mesa lavapipe $have is recent enough"
        return
    fi
    if ! command -v apt-get >/dev/null 2>&1; then
        log "no apt-get: install Mesa >= 24.3 (mesa-vulkan-drivers) yourself"
        return 1
    fi
    # shellcheck disable=SC1091
    . /etc/os-release
    case "${VERSION_CODENAME:-}" in
        bookworm)
            local src=/etc/apt/sources.list.d/mani-dock-backports.sources
            if [ ! -f "$src" ]; then
                # Same mirror and keyring as the stock Debian source, so nothing new is trusted.
                local stock uri keyring
                stock=$(grep -l -E '^Suites:.*\bbookworm\b' /etc/apt/sources.list.d/*.sources 2>/dev/null | head -n1 || true)
                if [ -n "$stock" ]; then
                    uri=$(awk '/^URIs:/{print $2; exit}' "$stock")
                    keyring=$(awk '/^Signed-By:/{print $2; exit}' "$stock")
                else
                    uri=$(awk '$1=="deb" && $3=="bookworm"{print $2; exit}' /etc/apt/sources.list 2>/dev/null || true)
                    keyring=/usr/share/keyrings/debian-archive-keyring.gpg
                fi
                if [ -z "${uri:-}" ]; then
                    log "cannot find the stock Debian apt source to derive bookworm-backports from"
                    return 1
                fi
                log "adding bookworm-backports ($uri)"
                printf 'Types: deb\nURIs: %s\nSuites: bookworm-backports\nComponents: main\nSigned-By: %s\n' \
                    "$uri" "${keyring:-/usr/share/keyrings/debian-archive-keyring.gpg}" | as_root tee "$src" >/dev/null
            fi
            as_root apt-get update -qq
            DEBIAN_FRONTEND=noninteractive as_root apt-get install -y -qq -t bookworm-backports \
                mesa-vulkan-drivers libvulkan1 >/dev/null
            ;;
        *)
            as_root apt-get update -qq
            DEBIAN_FRONTEND=noninteractive as_root apt-get install -y -qq mesa-vulkan-drivers libvulkan1 >/dev/null
            ;;
    esac
    log "Mesa lavapipe now $(mesa_version)"
}

install_venv() {
    local stamp="$VENV/.mani-dock-installed"
    local want
    want=$(cat pyproject.toml | sha256sum | cut -d' ' -f1)
    if [ -f "$stamp" ] && [ "$(cat "$stamp")" = "$want" ] && "$VENV/bin/python" -c "import mani_dock" 2>/dev/null; then
        log ".venv is up to date"
        return
    fi
    [ -x "$VENV/bin/python" ] || "$PYTHON" -m venv "$VENV"
    "$VENV/bin/python" -m pip install -q --upgrade pip
    log "installing mani-dock and its dependencies into .venv (first time: several minutes)"
    "$VENV/bin/python" -m pip install -q -e ".[dev]"
    # sapien pulls opencv-python (GUI build) which shares the cv2 folder with the headless one:
    # check the import works after every install.
    "$VENV/bin/python" -c "import cv2, sapien, mani_skill, torch, torchvision, mani_dock" >/dev/null
    echo "$want" >"$stamp"
    log ".venv ready"
}

install_vulkan_driver
install_venv

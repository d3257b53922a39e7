#!/usr/bin/env bash
# One-time (and idempotent) set-up of everything cliport6d needs on a Debian bookworm machine:
#   1. Debian packages (Vulkan loader, EGL/GL, libusb for open3d, ffmpeg-free video via imageio, g++
#      for torch.compile's CPU kernels: the 8-bit optimiser's fused update; chromium, which the tests
#      load the HTML evaluation browser in, headless).
#   2. Mesa >= 25 lavapipe from bookworm-backports, unpacked into .deps/mesa with its own ICD json,
#      only when no GPU Vulkan driver is present (SAPIEN rejects bookworm's Mesa 22.3).
#   3. .venv/ with `pip install -e .[dev,objects,cluster,tracking,lerobot]` under scripts/constraints.txt
#      (objects: LIBERO's household meshes, ~360 MB, installed as regular wheels as their README asks;
#      cluster: ray; tracking: mlflow; lerobot: the LeRobot export, with lerobot itself).
# A second run checks stamps and returns in about a second.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
log() { printf '[setup] %s\n' "$*"; }

SUDO=""
if [ "$(id -u)" != 0 ]; then SUDO="sudo"; fi

# ---- 1. Debian packages -------------------------------------------------------------------------
APT_PKGS=(g++ chromium libusb-1.0-0 libvulkan1 libegl1 libgl1 libglib2.0-0 libgomp1 libllvm15 libx11-xcb1 libxcb-dri3-0 libxcb-present0 libxcb-randr0 libxcb-shm0 libxcb-sync1 libxcb-xfixes0 libxshmfence1 libwayland-client0 libelf1 libzstd1 libexpat1)
missing=()
for p in "${APT_PKGS[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if [ ${#missing[@]} -gt 0 ]; then
  log "installing Debian packages: ${missing[*]}"
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}"
fi

# ---- 2. CPU Vulkan (lavapipe) when there is no GPU driver ---------------------------------------
has_gpu_vulkan() {
  local d f
  for d in /usr/share/vulkan/icd.d /etc/vulkan/icd.d; do
    for f in "$d"/*.json; do
      [ -e "$f" ] || continue
      case "$(basename "$f")" in lvp_icd*) ;; *) grep -qiE 'nvidia|radeon|intel' "$f" && return 0 ;; esac
    done
  done
  return 1
}
MESA_DIR="$ROOT/.deps/mesa"
MESA_ICD="$MESA_DIR/lvp_icd.json"
if has_gpu_vulkan && [ -z "${CLIPORT6D_FORCE_LAVAPIPE:-}" ]; then
  log "GPU Vulkan driver found: not installing lavapipe"
elif [ ! -f "$MESA_ICD" ]; then
  log "fetching Mesa lavapipe from bookworm-backports into .deps/mesa"
  work="$(mktemp -d)"
  mkdir -p "$work/etc/sources.list.d" "$work/etc/preferences.d" "$work/lists/partial" "$work/cache/archives/partial" "$work/debs"
  # The mirror already configured on this machine, with the backports suite added.
  mirror="$(grep -rhoE 'https?://[^ ]*debian/?( |$)' /etc/apt/sources.list /etc/apt/sources.list.d/ 2>/dev/null | grep -v security | head -n1 | tr -d ' ' || true)"
  mirror="${mirror:-http://deb.debian.org/debian}"
  echo "deb $mirror bookworm main" >"$work/etc/sources.list"
  echo "deb $mirror bookworm-backports main" >>"$work/etc/sources.list"
  cat >"$work/apt.conf" <<EOF
Dir::Etc::sourcelist "$work/etc/sources.list";
Dir::Etc::sourceparts "$work/etc/sources.list.d";
Dir::Etc::preferencesparts "$work/etc/preferences.d";
Dir::State::Lists "$work/lists";
Dir::Cache "$work/cache";
EOF
  export APT_CONFIG="$work/apt.conf"
  apt-get update -qq
  # Backports' Mesa 25 links bookworm's own LLVM 15 (installed system-wide in step 1).
  pkgs=(mesa-vulkan-drivers libdrm2 libdrm-amdgpu1 libdrm-common)
  (cd "$work/debs" && apt-get download -qq -t bookworm-backports "${pkgs[@]}")
  unset APT_CONFIG
  rm -rf "$MESA_DIR.tmp" && mkdir -p "$MESA_DIR.tmp"
  for deb in "$work"/debs/*.deb; do dpkg-deb -x "$deb" "$MESA_DIR.tmp"; done
  lib="$(find "$MESA_DIR.tmp" -name 'libvulkan_lvp.so' | head -n1)"
  [ -n "$lib" ] || { echo "[setup] libvulkan_lvp.so not found in the downloaded mesa-vulkan-drivers" >&2; exit 1; }
  rm -rf "$MESA_DIR" && mv "$MESA_DIR.tmp" "$MESA_DIR"
  lib="${lib/$MESA_DIR.tmp/$MESA_DIR}"
  ver="$(ls "$work"/debs/mesa-vulkan-drivers_*.deb | sed -E 's/.*_([0-9.]+)[-~+].*/\1/')"
  cat >"$MESA_ICD.tmp" <<EOF
{"file_format_version": "1.0.0", "ICD": {"library_path": "$lib", "api_version": "1.3.0"}, "mesa_version": "$ver"}
EOF
  mv "$MESA_ICD.tmp" "$MESA_ICD"
  rm -rf "$work"
  log "lavapipe $ver ready: $MESA_ICD"
fi

# ---- 3. Python environment ----------------------------------------------------------------------
PY="${PYTHON:-python3}"
stamp=".venv/.cliport6d-installed"
LEROBOT_VERSION=0.4.4
want="$( (cat pyproject.toml scripts/constraints.txt; echo "$LEROBOT_VERSION") | sha256sum | cut -c1-16)"
if [ ! -x .venv/bin/python ]; then
  log "creating .venv"
  "$PY" -m venv .venv
fi
if [ "$(cat "$stamp" 2>/dev/null)" != "$want" ]; then
  log "installing cliport6d into .venv (first time: several minutes; torch is large)"
  .venv/bin/python -m pip install -q --upgrade pip
  .venv/bin/python -m pip install -q -c scripts/constraints.txt -e ".[dev,objects,cluster,tracking,lerobot]"
  # lerobot 0.4.4 is the newest for Python 3.11 (0.5+ need 3.12) and pins torch < 2.11: its dataset
  # code runs on this torch, so it goes in without its pins (what that code imports: the extra above).
  .venv/bin/python -m pip install -q --no-deps "lerobot==$LEROBOT_VERSION"
  echo "$want" >"$stamp"
fi
log "ready (.venv/bin/python)"

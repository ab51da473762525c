#!/usr/bin/env bash
# Idempotent set-up of drive's pinned native dependencies.
#
# Installs, once per machine, into a cache outside the clone keyed by the
# pinned versions (so clean clones and CI reuse it):
#   torch==2.13.0 (tch 0.26 links exactly this libtorch)
#   mujoco==3.17.0 (mujoco-rs 7.0.0+mj-3.17.0 links its libmujoco.so)
#   dm-control==1.0.50 (suite XML models; the Python reference for parity)
# and lays stable symlinks under .deps/ that .cargo/config.toml points at.
#
# Env: DRIVE_DEPS_CACHE (default ~/.cache/drive), DRIVE_TORCH=cpu|full|auto
# (auto: full CUDA wheel set when an NVIDIA driver is found, else lean CPU).
set -euo pipefail

TORCH_VER=2.13.0
CUDART_VER=13.0.96
CUPTI_VER=13.0.85
MUJOCO_VER=3.17.0
DMC_VER=1.0.50

root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cache="${DRIVE_DEPS_CACHE:-$HOME/.cache/drive}"
flavour="${DRIVE_TORCH:-auto}"
# `--reference`: install the full wheel set (Python torch imports) for the
# side-by-side Python baselines (drive bench learner), leave .deps/ alone
# except for the .deps/reference link.
reference=0
if [ "${1:-}" = --reference ]; then reference=1; flavour=full; fi
if [ "$flavour" = auto ]; then
  if [ -e /proc/driver/nvidia/version ] || command -v nvidia-smi >/dev/null 2>&1; then
    flavour=full
  else
    flavour=cpu
  fi
fi
key="py$(python3 -c 'import sys;print(f"{sys.version_info[0]}{sys.version_info[1]}")')-torch${TORCH_VER}-${flavour}-mujoco${MUJOCO_VER}-dmc${DMC_VER}"
venv="$cache/$key"

say() { printf '[setup] %s\n' "$*" >&2; }

# 1. Debian packages: headless EGL rendering (Mesa on llvmpipe), python3-venv
#    for the wheel cache, fontconfig/freetype headers and a font for the plots,
#    Slurm and munge for the cluster test.
need_apt=()
egl_ok=1
for lib in libEGL.so.1 libEGL_mesa.so.0; do
  ldconfig -p 2>/dev/null | grep -q "$lib" || egl_ok=0
done
compgen -G "/usr/lib/*/dri/*swrast*" >/dev/null || compgen -G "/usr/lib/*/dri/libdril_dri.so" >/dev/null || egl_ok=0
[ $egl_ok = 1 ] || need_apt+=(libegl1 libegl-mesa0 libgl1-mesa-dri)
python3 -c 'import ensurepip, venv' >/dev/null 2>&1 || need_apt+=(python3-venv)
command -v pkg-config >/dev/null 2>&1 || need_apt+=(pkg-config)
pkg-config --exists fontconfig freetype2 2>/dev/null || need_apt+=(libfontconfig1-dev libfreetype-dev)
ls /usr/share/fonts/truetype/dejavu/DejaVuSans.ttf >/dev/null 2>&1 || need_apt+=(fonts-dejavu-core)
# Slurm and munge: tests/slurm.rs runs `drive sweep --slurm` on a private
# one-node cluster (the daemons live in /usr/sbin).
have() { command -v "$1" >/dev/null 2>&1 || [ -x "/usr/sbin/$1" ]; }
need_slurm=()
for tool in munged slurmctld slurmd sbatch squeue scontrol; do
  have "$tool" || need_slurm=(slurm-wlm munge)
done
if [ ${#need_apt[@]} -gt 0 ] || [ ${#need_slurm[@]} -gt 0 ]; then
  if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
    # Other processes may hold the apt lock for a while: wait for it.
    apt_get() { DEBIAN_FRONTEND=noninteractive apt-get -o DPkg::Lock::Timeout=600 "$@"; }
    say "installing ${need_apt[*]} ${need_slurm[*]}"
    apt_get update -qq >/dev/null
    [ ${#need_apt[@]} -eq 0 ] || apt_get install -y -qq "${need_apt[@]}" >/dev/null
    [ ${#need_slurm[@]} -eq 0 ] || apt_get install -y -qq --no-install-recommends "${need_slurm[@]}" >/dev/null
  else
    say "missing Debian packages; run: sudo apt-get install ${need_apt[*]} ${need_slurm[*]}"
    exit 1
  fi
fi

# 2. The pinned wheels, in a versioned virtualenv in the shared cache.
if [ ! -f "$venv/.complete" ]; then
  say "installing pinned wheels into $venv (once per machine)"
  rm -rf "$venv"   # a half-finished install from an interrupted run
  mkdir -p "$cache"
  python3 -m venv "$venv"
  pip="$venv/bin/pip"
  "$pip" install -q --upgrade pip >/dev/null 2>&1 || true
  if [ "$flavour" = full ]; then
    "$pip" install -q "torch==$TORCH_VER"
  else
    # Lean CPU set: libtorch_cpu.so still links libcudart/libcupti, nothing else of CUDA.
    "$pip" install -q --no-deps "torch==$TORCH_VER" "nvidia-cuda-runtime==$CUDART_VER" "nvidia-cuda-cupti==$CUPTI_VER" 2>&1 \
      | grep -v -e "dependency resolver" -e "torch $TORCH_VER requires" >&2 || true
    # Pure-Python deps so the reference benchmark can `import torch`.
  fi
  "$pip" install -q "mujoco==$MUJOCO_VER" "dm-control==$DMC_VER"
  # The lean set links for Rust but Python's torch (which wants cuDNN) does not import.
  check="import mujoco, dm_control.suite"; [ "$flavour" = full ] && check="$check, torch"
  MUJOCO_GL=egl "$venv/bin/python" -c "$check" \
    || { say "the installed wheels do not import"; exit 1; }
  touch "$venv/.complete"
fi

if [ $reference = 1 ]; then
  mkdir -p "$root/.deps"
  ln -sfn "$venv" "$root/.deps/reference"
  say "Python reference venv: $venv (linked as .deps/reference)"
  exit 0
fi

# 3. Stable symlinks inside the clone (.deps/ is git-ignored).
site="$("$venv/bin/python" -c 'import sysconfig;print(sysconfig.get_paths()["purelib"])')"
mkdir -p "$root/.deps/mujoco"
ln -sfn "$venv" "$root/.deps/venv"
ln -sfn "$site/torch" "$root/.deps/libtorch"
mjlib="$(ls "$site"/mujoco/libmujoco.so.* | head -n1)"
ln -sfn "$mjlib" "$root/.deps/mujoco/libmujoco.so"
ln -sfn "$mjlib" "$root/.deps/mujoco/$(basename "$mjlib")"
ln -sfn "$site/dm_control/suite" "$root/.deps/dmc_suite"
# Rewritten only when it changes: build.rs reruns (and drive rebuilds) on a new mtime.
[ "$(cat "$root/.deps/KEY" 2>/dev/null)" = "$key" ] || printf '%s\n' "$key" > "$root/.deps/KEY"

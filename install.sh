#!/usr/bin/env bash
# Installs talkinghead into ./.venv, with the system libraries headless OpenGL needs.
# Idempotent: a second run only checks. Usage: ./install.sh [--no-system]
set -euo pipefail
cd "$(dirname "$0")"

# Headless OpenGL: Mesa's EGL (llvmpipe without a GPU, the NVIDIA driver with one) and OSMesa.
# Debian package -> the library it provides, so a present library is not reinstalled.
declare -A libs=([libegl1]=libEGL.so.1 [libegl-mesa0]=libEGL_mesa.so.0 [libgl1-mesa-dri]=swrast_dri.so [libosmesa6]=libOSMesa.so)
if [ "${1:-}" != "--no-system" ]; then
  missing=()
  for pkg in "${!libs[@]}"; do
    if ! ldconfig -p | grep -q "${libs[$pkg]}" && ! find /usr/lib -name "${libs[$pkg]}*" -print -quit | grep -q .; then
      missing+=("$pkg")
    fi
  done
  if [ ${#missing[@]} -gt 0 ]; then
    if [ "$(id -u)" -eq 0 ]; then
      echo "install.sh: installing system packages: ${missing[*]}"
      apt-get update -qq
      DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "${missing[@]}" >/dev/null
    else
      echo "install.sh: missing system packages ${missing[*]}; run: sudo apt-get install ${missing[*]}" >&2
      exit 1
    fi
  fi
fi

[ -x .venv/bin/python ] || python3 -m venv .venv
.venv/bin/python -m pip install -q --disable-pip-version-check -e '.[test]'
# pyrender pins PyOpenGL==3.1.0, whose OSMesa binding lacks OSMesaCreateContextAttribs; 3.1.10
# works with pyrender on both backends. pip reports the pin as a conflict: that is expected.
.venv/bin/python -m pip install -q --disable-pip-version-check 'PyOpenGL==3.1.10' 2>&1 \
  | grep -v -e "dependency resolver does not currently" -e "pyrender .* requires PyOpenGL==3.1.0" || true
.venv/bin/python -c "import OpenGL; assert OpenGL.__version__ == '3.1.10', OpenGL.__version__"
echo "install.sh: talkinghead installed in .venv (run .venv/bin/talkinghead --help)"

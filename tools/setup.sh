#!/usr/bin/env bash
# Installs what a make target needs, so that any target works alone on a fresh machine:
#   tools/setup.sh venv            .venv with the pinned Python packages (pyproject.toml + constraints.txt)
#   tools/setup.sh debs GROUP...   Debian packages of those groups (see DEBS below); as root they are
#                                  installed with apt-get, otherwise the exact command is printed.
set -euo pipefail
cd "$(dirname "$0")/.."

# Debian packages per group. Keep in step with README.md ("What the commands install").
declare -A DEBS=(
  [build]="gcc make"
  [cross]="gcc-arm-none-eabi libnewlib-arm-none-eabi"
  [bench]="valgrind"
  [qemu]="qemu-system-arm"
  [fuzz]="clang libclang-rt-14-dev"
  [ui]="chromium fonts-dejavu-core"   # operator UI tests: Playwright drives Debian's chromium
)

venv() {
  local py=${PYTHON:-python3}
  if ! "$py" -c 'import sys; sys.exit(sys.version_info < (3, 11))' 2>/dev/null; then
    echo "error: Python 3.11 or newer is needed ($py is $("$py" --version 2>&1))." >&2
    exit 1
  fi
  local want have=""
  want=$(cat pyproject.toml constraints.txt | sha256sum | cut -d' ' -f1)
  [ -f .venv/.installed ] && have=$(cat .venv/.installed)
  if [ "$want" = "$have" ] && [ -x .venv/bin/python ]; then
    return 0
  fi
  echo "setup: creating .venv and installing the pinned Python packages (one minute or two)..."
  [ -x .venv/bin/python ] || "$py" -m venv .venv
  .venv/bin/python -m pip install --quiet --disable-pip-version-check -c constraints.txt -e '.[test,cluster]'
  echo "$want" > .venv/.installed
  echo "setup: .venv ready"
}

debs() {
  local missing=() group pkg
  for group in "$@"; do
    [ -n "${DEBS[$group]+x}" ] || { echo "error: unknown package group '$group'" >&2; exit 2; }
    for pkg in ${DEBS[$group]}; do
      if ! dpkg-query -W -f='${Status}' "$pkg" 2>/dev/null | grep -q 'install ok installed'; then
        missing+=("$pkg")
      fi
    done
  done
  [ ${#missing[@]} -eq 0 ] && return 0
  local line="apt-get install -y --no-install-recommends ${missing[*]}"
  if [ "$(id -u)" -ne 0 ]; then
    echo "error: missing Debian packages. Run as root:" >&2
    echo "  apt-get update && $line" >&2
    exit 1
  fi
  echo "setup: installing Debian packages: ${missing[*]}"
  # Refresh the package lists when they are absent or older than a day.
  if [ -z "$(find /var/lib/apt/lists -maxdepth 1 -name '*Packages*' -mtime -1 2>/dev/null | head -1)" ]; then
    apt-get update -q >/dev/null
  fi
  DEBIAN_FRONTEND=noninteractive $line -q >/dev/null
}

case "${1:-}" in
  venv) venv ;;
  debs) shift; debs "$@" ;;
  *) echo "usage: tools/setup.sh venv | debs GROUP..." >&2; exit 2 ;;
esac

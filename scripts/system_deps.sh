#!/usr/bin/env bash
# Install the Debian packages cgb needs (EGL for headless rendering) when they are missing.
# As root we install them; otherwise we print the exact apt line and fail.
set -euo pipefail
optional=0
if [ "${1:-}" = "--optional" ]; then optional=1; shift; fi
missing=()
for pkg in "$@"; do
  dpkg-query -W -f='${Status}' "$pkg" 2>/dev/null | grep -q "install ok installed" || missing+=("$pkg")
done
[ ${#missing[@]} -eq 0 ] && exit 0
if [ "$(id -u)" -eq 0 ] && command -v apt-get >/dev/null; then
  echo "installing Debian packages: ${missing[*]}"
  export DEBIAN_FRONTEND=noninteractive
  if apt-get update -qq && apt-get install -y -qq --no-install-recommends "${missing[@]}"; then
    exit 0
  fi
  [ "$optional" -eq 1 ] && { echo "optional packages not installed: ${missing[*]} (tests that need them skip)"; exit 0; }
  exit 1
elif [ "$optional" -eq 1 ]; then
  echo "optional Debian packages missing: ${missing[*]} (tests that need them skip); to add them:" >&2
  echo "  sudo apt-get install -y ${missing[*]}" >&2
  exit 0
else
  echo "cgb needs these Debian packages; run:" >&2
  echo "  sudo apt-get install -y ${missing[*]}" >&2
  exit 1
fi

#!/usr/bin/env bash
# Install the system packages the vcan suite needs, when they are missing (Debian/Ubuntu, as root).
#
#   tools/vcan/install-deps.sh          # can-utils (cansend, candump), iproute2
#   tools/vcan/install-deps.sh --uml    # and what tools/vcan/uml-run needs: user-mode-linux,
#                                       # busybox-static (insmod, poweroff in the guest), gcc (the ptrace shim)
# Exits non-zero, naming what is missing, when it cannot install (not root, no apt-get).
set -euo pipefail

uml=0
[ "${1:-}" = "--uml" ] && uml=1

missing=()
need() {  # need PACKAGE TEST-COMMAND...
    local pkg=$1; shift
    "$@" >/dev/null 2>&1 || missing+=("$pkg")
}
need can-utils command -v cansend
need can-utils command -v candump
need iproute2 command -v ip
if [ "$uml" = 1 ]; then
    need user-mode-linux command -v linux.uml
    need user-mode-linux sh -c 'ls /usr/lib/uml/modules/*/kernel/drivers/net/can/vcan.ko'
    need busybox-static command -v busybox
    need gcc command -v gcc
    need libc6-dev test -e /usr/include/stdio.h
    need util-linux command -v taskset
fi
[ ${#missing[@]} -eq 0 ] && exit 0

# shellcheck disable=SC2207
pkgs=($(printf '%s\n' "${missing[@]}" | sort -u))
if [ "$(id -u)" -ne 0 ] || ! command -v apt-get >/dev/null 2>&1; then
    echo "install-deps: missing packages: ${pkgs[*]}; install them with: sudo apt-get install ${pkgs[*]}" >&2
    exit 1
fi
echo "install-deps: installing ${pkgs[*]}"
export DEBIAN_FRONTEND=noninteractive
apt-get update -qq
apt-get install -y -qq --no-install-recommends "${pkgs[@]}" </dev/null

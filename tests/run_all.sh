#!/usr/bin/env bash
# Install what the tests need and run the whole suite: the README's test command, and CI's.
#
#   1. Debian packages: the Cortex-M cross compiler (cross-build tests), rt-tests (cyclictest: the latency
#      floor beside every real-time HIL figure) and, for the vcan
#      tests on a kernel without CAN, what the VM needs (hil/can/vm.py installs those itself).
#   2. ddtrack with its test extras (pip, editable).
#   3. pytest on the host; the vcan-marked tests need SocketCAN: where this kernel has it
#      they run in step 3 directly, otherwise step 4 runs them inside the VM (`ddtrack hil vm`).
set -euo pipefail
cd "$(dirname "$0")/.."

apt_pkgs=(gcc make gcc-arm-none-eabi libnewlib-arm-none-eabi rt-tests)
missing=()
for p in "${apt_pkgs[@]}"; do dpkg -s "$p" >/dev/null 2>&1 || missing+=("$p"); done
if [ ${#missing[@]} -gt 0 ]; then
    if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
        echo "run_all: installing ${missing[*]}"
        apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "${missing[@]}" >/dev/null
    else
        echo "run_all: missing Debian packages ${missing[*]} (not root: the tests that need them will skip)"
    fi
fi

python3 -m pip install -q --disable-pip-version-check -e '.[test]'

if python3 -c 'import socket; socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW).close()' 2>/dev/null; then
    python3 -m pytest -q "$@"
else
    python3 -m pytest -q -m "not vcan" "$@"
    if python3 -m pytest -q -m vcan --collect-only >/dev/null 2>&1; then
        echo "run_all: this kernel has no SocketCAN; running the vcan tests in a VM (hil/can/vm.py)"
        python3 -m ddtrack.hil.can.vm -- python3 -m pytest -q -p no:cacheprovider -m vcan "$@"
    else
        echo "run_all: no vcan-marked tests collected"
    fi
fi

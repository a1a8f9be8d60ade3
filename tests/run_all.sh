#!/usr/bin/env bash
# Install what the tests need and run the whole suite: the README's test command, and CI's.
#
#   bash tests/run_all.sh [--no-vm] [PYTEST ARGS...]      (DDTRACK_NO_VM=1 = --no-vm)
#
#   1. Debian packages (as root): the Cortex-M cross compiler (cross-build tests), rt-tests (cyclictest:
#      the latency floor beside every real-time HIL figure); python3-venv if needed.
#   2. A Python environment: the active virtual environment if there is one, else .venv here
#      (created on first use; DDTRACK_VENV=DIR to put it elsewhere). PEP 668 systems (Debian 12)
#      refuse pip outside one. ddtrack goes in editable, with its test extras.
#   3. Host stage: pytest on the host (all tests where this kernel has SocketCAN, else all but vcan).
#   4. VM stage: where the kernel has no CAN, the vcan-marked tests inside a small VM
#      (`ddtrack hil vm`, hil/can/vm.py) with the same interpreter (the VM sees the host's files, except
#      /tmp: keep DDTRACK_VENV out of /tmp). Setting it up needs root; DDTRACK_VM_TIMEOUT=S (default 2700).
#
# The last line is the combined verdict of both stages; the exit status is 0 only if no stage failed.
set -uo pipefail
cd "$(dirname "$0")/.."

no_vm=${DDTRACK_NO_VM:-0}
args=()
for a in "$@"; do
    if [ "$a" = "--no-vm" ]; then no_vm=1; else args+=("$a"); fi
done
say() { echo "run_all: $*"; }
is_root() { [ "$(id -u)" = 0 ]; }

# -- 1. Debian packages ----------------------------------------------------------------------------------
in_venv=$(python3 -c 'import sys; print(int(sys.prefix != sys.base_prefix))')
apt_pkgs=(gcc make gcc-arm-none-eabi libnewlib-arm-none-eabi cppcheck valgrind rt-tests iproute2)
missing=()
if command -v dpkg >/dev/null; then
    for p in "${apt_pkgs[@]}"; do dpkg -s "$p" >/dev/null 2>&1 || missing+=("$p"); done
fi
if [ ${#missing[@]} -gt 0 ]; then
    if is_root && command -v apt-get >/dev/null; then
        say "installing ${missing[*]}"
        apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "${missing[@]}" >/dev/null \
            || { say "FAILED: apt-get install ${missing[*]}"; exit 1; }
    else
        say "missing Debian packages ${missing[*]} (not root: the tests that need them will skip)"
    fi
fi

# -- 2. Python environment -------------------------------------------------------------------------------
if [ "$in_venv" = 1 ]; then
    py=$(python3 -c 'import sys; print(sys.executable)')
    say "using the active virtual environment ($py)"
else
    venv=${DDTRACK_VENV:-.venv}
    if [ ! -x "$venv/bin/python" ]; then
        say "creating the virtual environment $venv (python3 -m venv)"
        if ! python3 -m venv "$venv" >/dev/null 2>&1; then
            rm -rf "$venv"
            # Debian's system python makes venvs only with python3-venv (ensurepip's wheels)
            if is_root && command -v apt-get >/dev/null; then
                say "installing python3-venv"
                apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq python3-venv >/dev/null
            fi
            python3 -m venv "$venv" || { say "FAILED: python3 -m venv $venv (Debian/Ubuntu: apt install python3-venv)"; exit 1; }
        fi
    fi
    # Activated for the rest of this script: the VM tools pip installs (vng calls virtme-run) are found on PATH.
    . "$venv/bin/activate"
    py=$(cd "$venv/bin" && pwd)/python
    say "using $py (activate it with: . $venv/bin/activate)"
fi
"$py" -m pip install -q --disable-pip-version-check -e '.[test]' || { say "FAILED: pip install -e '.[test]'"; exit 1; }

# -- 3. host stage, 4. VM stage --------------------------------------------------------------------------
host=FAILED vm=
if "$py" -c 'import socket; socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW).close()' 2>/dev/null; then
    "$py" -m pytest -q ${args[@]+"${args[@]}"} && host=passed
    vm="not needed (this kernel has SocketCAN: the vcan tests ran in the host stage)"
else
    "$py" -m pytest -q -m "not vcan" ${args[@]+"${args[@]}"} && host=passed
    how="to run it: as root, bash tests/run_all.sh (it sets the VM up once; later runs need no root if the VM is set up)"
    if [ "$no_vm" = 1 ]; then
        vm="SKIPPED (--no-vm / DDTRACK_NO_VM=1)"
        say "VM stage skipped (--no-vm / DDTRACK_NO_VM=1): the vcan tests did not run; $how"
    elif ! vcan_ids=$("$py" -m pytest -q -p no:cacheprovider -m vcan --collect-only ${args[@]+"${args[@]}"} 2>/dev/null); then
        vm="not needed (no vcan-marked tests selected)"
    elif ! is_root && ! reason=$("$py" -m ddtrack.hil.can.vm --setup-only --quiet 2>&1); then
        vm="SKIPPED (not root)"
        say "VM stage skipped: not root, and the VM is not set up (${reason##*error: }); the vcan tests did not run; $how"
    elif ! is_root && [ ! -w "${DDTRACK_VM_CACHE:-/var/cache/ddtrack-vm}" ]; then
        vm="SKIPPED (not root)"
        say "VM stage skipped: not root, and the VM cache ${DDTRACK_VM_CACHE:-/var/cache/ddtrack-vm} is not writable" \
            "(DDTRACK_VM_CACHE=DIR picks another); the vcan tests did not run; $how"
    else
        # Only the files that hold vcan tests: collecting the whole suite imports every test module, minutes
        # under TCG (given arguments are passed as they are); no plugin autoload (the vcan tests use neither
        # hypothesis nor pytest-benchmark; scanning every package's entry points over 9p takes minutes).
        vm_args=(${args[@]+"${args[@]}"})
        if [ ${#vm_args[@]} -eq 0 ]; then
            mapfile -t vm_args < <(printf '%s\n' "$vcan_ids" | sed -n 's/::.*//p' | sort -u)
        fi
        say "this kernel has no SocketCAN; running the vcan tests in a VM (hil/can/vm.py): ${vm_args[*]}"
        vm_t0=$SECONDS
        if "$py" -m ddtrack.hil.can.vm --timeout "${DDTRACK_VM_TIMEOUT:-2700}" -- env PYTEST_DISABLE_PLUGIN_AUTOLOAD=1 "$py" -m pytest -q -p no:cacheprovider -m vcan "${vm_args[@]}"; then
            vm=passed
        else
            vm="FAILED (exit $?)"
        fi
        vm="$vm in $((SECONDS - vm_t0)) s"
    fi
fi

# -- 5. multicast stage: the HIL node-process tests (kill, stop/resume) over python-can's udp_multicast,
#       inside a private network namespace with only loopback, so no multicast leaves this machine.
mc="not run (pytest arguments given)"
if [ ${#args[@]} -eq 0 ]; then
    if is_root && command -v unshare >/dev/null && command -v ip >/dev/null; then
        say "multicast stage: tests/test_can_procs.py in a private network namespace (unshare -n, loopback only)"
        if DDTRACK_NETNS=1 unshare -n sh -c 'ip link set lo up && ip link set lo multicast on &&
                ip route add 224.0.0.0/4 dev lo && exec "$0" -m pytest -q -p no:cacheprovider -m "not vcan" \
                tests/test_can_procs.py' "$py"; then
            mc=passed
        else
            mc="FAILED"
        fi
    else
        mc="SKIPPED (needs root, unshare and ip for a private network namespace)"
        say "multicast stage skipped: $mc"
    fi
fi

if [ "$host" = passed ] && [[ "$vm" != FAILED* ]] && [[ "$mc" != FAILED* ]]; then verdict=PASS; rc=0; else verdict=FAIL; rc=1; fi
say "$verdict: host stage $host; VM stage $vm; multicast stage $mc"
exit $rc

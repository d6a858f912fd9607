#!/usr/bin/env bash
# Compile rins-fw's numba kernels on the host into CACHE_DIR, for the vcan test VM.
#
# Usage: scripts/vcan/warm-numba-cache.sh CACHE_DIR   (RINS_PYTHON: the Python with the project; default python3)
#
# rins-fw compiles its numba kernels (cache=True) when it builds the emulator, before
# it prints its "... SIGINT/SIGTERM stops" line. LLVM under QEMU's software emulation
# takes minutes for what takes seconds here, so the VM gets a cache made here: for the
# generic x86-64 CPU (NUMBA_CPU_NAME=generic, so it is valid on the emulated CPU) in a
# folder the guest can write (numba insists), with the same source paths (the guest's
# root is this root). guest-init.sh sets the same NUMBA_CPU_NAME and
# NUMBA_CACHE_DIR=$RINS_OUT/numba-cache. A kernel missing from the cache is compiled
# in the guest: slower, never wrong.
set -euo pipefail

here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
repo="$(cd "$here/../.." && pwd)"
[[ $# -eq 1 ]] || { echo "usage: $0 CACHE_DIR" >&2; exit 2; }
cache_dir="$1"
ready_timeout_s=180
mkdir -p "$cache_dir"
export NUMBA_CACHE_DIR="$cache_dir" NUMBA_CPU_NAME=generic

for fd_flag in "" --fd; do
    err="$(mktemp)"
    # shellcheck disable=SC2086
    "${RINS_PYTHON:-python3}" -m firmware_sim.cli --interface virtual --channel vcan-numba-warm $fd_flag --speed max \
        --config "$here/loopback.toml" 2> "$err" > /dev/null &
    pid=$!
    for ((i = 0; i < ready_timeout_s * 10; i++)); do
        grep -q "SIGINT/SIGTERM stops" "$err" && break
        kill -0 "$pid" 2>/dev/null || break
        sleep 0.1
    done
    kill -INT "$pid" 2>/dev/null || true
    status=0
    wait "$pid" || status=$?
    if [[ $status -ne 0 ]]; then
        echo "warm-numba-cache: rins-fw $fd_flag exited $status: $(tail -n1 "$err")" >&2
        rm -f "$err"
        exit 1
    fi
    rm -f "$err"
done
echo "warm-numba-cache: $(find "$cache_dir" -name '*.nbi' | wc -l) kernels cached in $cache_dir" >&2

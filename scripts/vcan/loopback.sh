#!/usr/bin/env bash
# The real-SocketCAN loopback job: run inside the vcan test VM (scripts/vcan/run-vm.sh)
# or directly on a host whose kernel has vcan. It judges nothing: every step's output
# and exit status go into OUT_DIR, and tests/vcan/test_vcan_loopback.py asserts on them.
#
# Usage: scripts/vcan/loopback.sh [OUT_DIR [CHANNEL]]   (defaults: $RINS_OUT, vcan0)
# Environment: RINS_VCAN_RUN_S (rins-host run --duration, device seconds, default 2.5),
#              RINS_VCAN_SPEED (rins-fw --speed, default 0.25: in the VM the emulator
#              keeps its schedule at that speed), RINS_VCAN_MODES (default "classic fd"),
#              RINS_VCAN_SEQUENCE (default OPT8), RINS_VCAN_BENCH (default 1: then
#              bench.sh too; 0: not), RINS_PYTHON (the Python that has the project
#              installed; default python3 on PATH).
#
# OUT_DIR/
#   vcan-up.log, vcan-up.rc         modprobe vcan, ip link add/mtu 72/up
#   socket.log, socket.rc, socket/  python-can and cansend/candump, classic and FD
#   MODE/ (classic, fd)             the two-process run:
#     candump.log                   candump -L of the whole run
#     fw.log fw.rc                  rins-fw (stopped with SIGINT after the host is done)
#     host.log host.out host.rc     rins-host run: its recorded log, its output, its status
#     timing.env                    rins-fw --speed and the wall time of the two-process run
#   bench/, bench.log, bench.rc     scripts/vcan/bench.sh: send, monitor and the bus flags
set -uo pipefail

here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
repo="$(cd "$here/../.." && pwd)"
out="${1:-${RINS_OUT:?no OUT_DIR given and RINS_OUT unset}}"
ch="${2:-vcan0}"
py="${RINS_PYTHON:-python3}"   # the interpreter that runs the tests (tests/vcan/conftest.py sets it)
run_s="${RINS_VCAN_RUN_S:-2.5}"
speed="${RINS_VCAN_SPEED:-0.25}"
modes="${RINS_VCAN_MODES:-classic fd}"
sequence="${RINS_VCAN_SEQUENCE:-OPT8}"
# Both programs start at once (their imports take 30-90 s each under TCG); rins-host
# waits up to host_timeout_s for the device's Identity, each CommandAck and each state.
host_timeout_s=150
stop_timeout_s=30
mkdir -p "$out"

# shellcheck source=job-lib.sh
. "$here/job-lib.sh"   # now, elapsed, stop

"$here/vcan-up.sh" "$ch" > "$out/vcan-up.log" 2>&1
echo $? > "$out/vcan-up.rc"
[[ $(cat "$out/vcan-up.rc") == 0 ]] || exit 1

"$py" "$here/socket_check.py" "$ch" "$out/socket" > "$out/socket.log" 2>&1
echo $? > "$out/socket.rc"

for mode in $modes; do
    d="$out/$mode"
    mkdir -p "$d"
    fd_flag=()
    [[ $mode == fd ]] && fd_flag=(--fd)
    stdbuf -oL candump -L "$ch" > "$d/candump.log" 2> "$d/candump.err" &
    dump_pid=$!
    t0=$(now)
    "$py" -m firmware_sim.cli --interface socketcan --channel "$ch" "${fd_flag[@]}" --speed "$speed" \
        --config "$here/loopback.toml" > "$d/fw.log" 2>&1 &
    fw_pid=$!
    "$py" -m host_tools.cli run --interface socketcan --channel "$ch" "${fd_flag[@]}" \
        --sequence "$sequence" --duration "$run_s" --timeout "$host_timeout_s" \
        -o "$d/host.log" > "$d/host.out" 2>&1
    echo $? > "$d/host.rc"
    t_host=$(now)
    stop "$fw_pid" INT > "$d/fw.rc"
    sleep 0.2   # the last frames reach candump
    stop "$dump_pid" TERM > "$d/candump.rc"
    {
        echo "speed=$speed"
        echo "wall_s=$(elapsed "$t0" "$t_host")"
    } > "$d/timing.env"
done

if [[ ${RINS_VCAN_BENCH:-1} != 0 ]]; then
    "$here/bench.sh" "$out/bench" "$ch" > "$out/bench.log" 2>&1
    echo $? > "$out/bench.rc"
fi
exit 0

#!/usr/bin/env bash
# The vcan bench job: `rins-host send`, `rins-host monitor` and python-can's bus flags
# over real SocketCAN, with rins-fw running. loopback.sh runs it after its two-process
# runs, in the same VM boot (or directly on a host whose kernel has vcan). Like
# loopback.sh it judges nothing: every output and exit status goes into OUT_DIR and
# tests/vcan/test_vcan_bench.py asserts on them on the host.
#
# Usage: scripts/vcan/bench.sh OUT_DIR [CHANNEL [SILENT_CHANNEL]]   (defaults vcan0, vcan1)
# Environment: RINS_PYTHON (the Python with the project; default python3),
#              RINS_VCAN_SPEED (rins-fw --speed, default 0.25, as loopback.sh).
#
# What runs, in this order (each bus named the way a user would name it):
#   candump -L CHANNEL, candump -L SILENT_CHANNEL          for the whole job
#   at once:
#   rins-fw --bus-config bench.ini:gimbal --filter 080:7F0 --config bench.toml --speed S
#       the bus only from the file's [gimbal] section ([default] names another bus);
#       the kernel filter passes the host's IDs 0x080-0x08F only
#   rins-host monitor --bus-env --bus-kwargs fd=True --filter 010:7F0 080:7E0 100:7F0 700:7FF
#       interface and channel from CAN_INTERFACE/CAN_CHANNEL; fd=True through --bus-kwargs
#       (socketcan gives a classic socket no FD frame); the filter passes the DBC's ID ranges.
#       No terminal: one summary line per second; SIGINT at the end (Ctrl-C)
#   rins-host send REQUEST_IDENTITY -i socketcan -c SILENT_CHANNEL   (nothing listens there)
#   once the monitor prints:   RINS_BUS_ENV=1 CAN_INTERFACE CAN_CHANNEL rins-host send REQUEST_IDENTITY
#   once that has returned:    cansend 3x 0x123 (an ID outside both filters) and 0x081 with
#                              one byte (SeqUploadBegin of a wrong length: inside both), then
#                              rins-host send CLEAR_FAULT --bus-config bench.ini:gimbal
#                              (the device is IDLE: nothing to clear)
#   the device's next DeviceDiag, 3 more monitor lines, SIGINT to the monitor, SIGINT to
#   rins-fw, SIGTERM to candump
# Two sends never talk to one device at once: a CommandAck names the message and counter
# it answers, not the host, so a host would take another's ack for its own.
#
# OUT_DIR/
#   silent-up.log, silent-up.rc         vcan-up.sh SILENT_CHANNEL
#   bench.ini                           the python-can config file used
#   candump.log, candump-silent.log     candump -L of CHANNEL / SILENT_CHANNEL (and .err, .rc)
#   fw.log fw.rc                        rins-fw
#   monitor.out monitor.err monitor.rc  rins-host monitor (stdout: its lines, then the report)
#   send-identity.{out,err,rc}          send REQUEST_IDENTITY (the device answers)
#   send-rejected.{out,err,rc}          send CLEAR_FAULT (the device refuses)
#   send-silent.{out,err,rc}            send REQUEST_IDENTITY on SILENT_CHANNEL (no answer)
#   injected.txt                        the frames cansend put on CHANNEL
#   timing.env                          t0 (epoch s, the clock of candump's timestamps) and the
#                                       wall time of each phase, s
set -uo pipefail

here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
out="${1:?usage: bench.sh OUT_DIR [CHANNEL [SILENT_CHANNEL]]}"
ch="${2:-vcan0}"
silent="${3:-vcan1}"
py="${RINS_PYTHON:-python3}"
speed="${RINS_VCAN_SPEED:-0.25}"
# Python start-up under TCG takes 30-90 s per process (more when several start at once).
ready_timeout_s=300       # the monitor's first line; the device's Identity for the first send
answer_timeout_s=60       # the device's answers once it is up
silent_timeout_s=10       # what the send on SILENT_CHANNEL waits for
process_limit_s=600       # no send outlives this (import included)
stop_timeout_s=30
mkdir -p "$out"
# shellcheck source=job-lib.sh
. "$here/job-lib.sh"   # now, elapsed, stop, wait_lines

# Only the commands below name the environment they read.
unset CAN_INTERFACE CAN_CHANNEL CAN_BITRATE CAN_CONFIG RINS_BUS_ENV
pids=()
cleanup() { local p; for p in "${pids[@]}"; do kill -KILL "$p" 2>/dev/null; done; }
trap cleanup EXIT

"$here/vcan-up.sh" "$silent" > "$out/silent-up.log" 2>&1
echo $? > "$out/silent-up.rc"

cat > "$out/bench.ini" <<EOF
# python-can config file: [default] is read first, then the section named after the colon.
[default]
interface = virtual
channel = not-the-bench
[gimbal]
interface = socketcan
channel = $ch
EOF

t0=$(now)
stdbuf -oL candump -L "$ch" > "$out/candump.log" 2> "$out/candump.err" &
dump_pid=$!
stdbuf -oL candump -L "$silent" > "$out/candump-silent.log" 2> "$out/candump-silent.err" &
dump_silent_pid=$!
"$py" -m firmware_sim.cli --bus-config "$out/bench.ini:gimbal" --filter 080:7F0 \
    --config "$here/bench.toml" --speed "$speed" > "$out/fw.log" 2>&1 &
fw_pid=$!
CAN_INTERFACE=socketcan CAN_CHANNEL="$ch" "$py" -m host_tools.cli monitor --bus-env --bus-kwargs fd=True \
    --filter 010:7F0 080:7E0 100:7F0 700:7FF > "$out/monitor.out" 2> "$out/monitor.err" &
mon_pid=$!
timeout -k 10 "$process_limit_s" "$py" -m host_tools.cli send REQUEST_IDENTITY -i socketcan -c "$silent" \
    --timeout "${silent_timeout_s}s" > "$out/send-silent.out" 2> "$out/send-silent.err" &
silent_pid=$!
pids=("$dump_pid" "$dump_silent_pid" "$fw_pid" "$mon_pid" "$silent_pid")

# The first send starts once the monitor listens, so the monitor sees every host frame, and
# once the device is up (its first DeviceStatus), so that it acks both of the send's frames:
# in a starved guest the monitor has listened 53 s before the device's first frame, and the
# send's counter sync went to no one (a CI run of 2026-12-16).
wait_lines "$out/monitor.out" '^t=' 1 "$ready_timeout_s" "$mon_pid"
wait_lines "$out/candump.log" ' 100#' 1 "$ready_timeout_s" "$fw_pid"
t_monitor=$(now)
RINS_BUS_ENV=1 CAN_INTERFACE=socketcan CAN_CHANNEL="$ch" timeout -k 10 "$process_limit_s" \
    "$py" -m host_tools.cli send REQUEST_IDENTITY --timeout "${ready_timeout_s}s" \
    > "$out/send-identity.out" 2> "$out/send-identity.err"
echo $? > "$out/send-identity.rc"
t_identity=$(now)

{
    for _ in 1 2 3; do cansend "$ch" 123#DEADBEEF && echo "123#DEADBEEF"; done
    cansend "$ch" 081#00 && echo "081#00"
} > "$out/injected.txt" 2>&1

timeout -k 10 "$process_limit_s" "$py" -m host_tools.cli send CLEAR_FAULT --bus-config "$out/bench.ini:gimbal" \
    --timeout "${answer_timeout_s}s" > "$out/send-rejected.out" 2> "$out/send-rejected.err"
echo $? > "$out/send-rejected.rc"
wait "$silent_pid"; echo $? > "$out/send-silent.rc"
t_sends=$(now)

# The device's next DeviceDiag (0x102, 1 Hz of device time) counts what it received up
# to now; a few more monitor lines (one a second); then Ctrl-C: the monitor prints
# inspect's report.
diags=$(grep -c ' 102#' "$out/candump.log" || true)
wait_lines "$out/candump.log" ' 102#' $((diags + 1)) 60 "$fw_pid"
lines=$(grep -c '^t=' "$out/monitor.out" || true)
wait_lines "$out/monitor.out" '^t=' $((lines + 3)) 30 "$mon_pid"
stop "$mon_pid" INT > "$out/monitor.rc"
t_monitor_end=$(now)
stop "$fw_pid" INT > "$out/fw.rc"
sleep 0.2   # the last frames reach candump
stop "$dump_pid" TERM > "$out/candump.rc"
stop "$dump_silent_pid" TERM > "$out/candump-silent.rc"
{
    echo "speed=$speed"
    echo "t0=$t0"
    echo "monitor_ready_s=$(elapsed "$t0" "$t_monitor")"
    echo "send_identity_s=$(elapsed "$t_monitor" "$t_identity")"
    echo "send_rejected_s=$(elapsed "$t_identity" "$t_sends")"
    echo "monitor_stop_s=$(elapsed "$t_sends" "$t_monitor_end")"
    echo "wall_s=$(elapsed "$t0" "$(now)")"
} > "$out/timing.env"
exit 0

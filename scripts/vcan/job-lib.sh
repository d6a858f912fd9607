# Shell helpers of the vcan jobs (loopback.sh, bench.sh); sourced, not run.
# stop_timeout_s: how long stop() waits for a signalled process before SIGKILL.
stop_timeout_s=${stop_timeout_s:-30}

now() { date +%s.%N; }
elapsed() { awk -v a="$1" -v b="$2" 'BEGIN { printf "%.2f", b - a }'; }

# Stop a background process with SIGNAL, wait at most stop_timeout_s, then SIGKILL.
# Prints its exit status, or "killed".
stop() {
    local pid=$1 sig=$2 t=0
    kill "-$sig" "$pid" 2>/dev/null
    while kill -0 "$pid" 2>/dev/null && ((t < stop_timeout_s * 10)); do sleep 0.1; ((t++)); done
    if kill -0 "$pid" 2>/dev/null; then
        kill -KILL "$pid"; wait "$pid" 2>/dev/null; echo killed
    else
        wait "$pid"; echo $?
    fi
}

# wait_lines FILE PATTERN COUNT TIMEOUT_S PID: wait until FILE has COUNT lines matching
# the extended regex PATTERN, PID has exited, or TIMEOUT_S passed. Returns 0 only in the first case.
wait_lines() {
    local file=$1 pattern=$2 count=$3 timeout_s=$4 pid=$5 t=0
    while ((t < timeout_s * 10)); do
        (($(grep -cE "$pattern" "$file" 2>/dev/null || true) >= count)) && return 0
        kill -0 "$pid" 2>/dev/null || return 1
        sleep 0.1; ((t++))
    done
    return 1
}

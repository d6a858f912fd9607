#!/bin/sh
# PID 1 of the vcan test VM after switch_root: the root is the host's own filesystem,
# read-only over 9p. Mount what a process needs, the project share at the project's
# path, mount the writable job share (9p tag "job") at /tmp/job, point the kernel's module loader at the unpacked Debian kernel
# tree (the host has no /lib/modules of this kernel), run the job script, store its
# exit status in the share and power off.
PATH=/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin
export PATH

mount -t proc proc /proc
mount -t sysfs sys /sys
mountpoint -q /dev || mount -t devtmpfs dev /dev
mkdir -p /dev/pts /dev/shm
mount -t devpts devpts /dev/pts
mount -t tmpfs tmpfs /dev/shm
mount -t tmpfs tmpfs /tmp
mount -t tmpfs tmpfs /run

modtree=
project=
for arg in $(cat /proc/cmdline); do
    case "$arg" in
        rins_modtree=*) modtree="${arg#rins_modtree=}" ;;
        rins_project=*) project="${arg#rins_project=}" ;;
    esac
done

# The project (9p tag "project", read-only) at its own path: the tmpfs on /tmp above
# hides a project that lives under /tmp, as a CI clone may.
if [ -n "$project" ]; then
    mkdir -p "$project" 2>/dev/null
    mount -t 9p -o trans=virtio,version=9p2000.L,msize=512000,ro project "$project" \
        || echo "guest: mounting the project share at $project failed"
fi

finish() {
    echo "$1" > /tmp/job/guest.rc
    sync
    umount /tmp/job
    echo "guest: job exit status $1"
    busybox poweroff -f
}

mkdir -p /tmp/job
if ! mount -t 9p -o trans=virtio,version=9p2000.L,msize=512000 job /tmp/job; then
    echo "guest: mounting the job share failed"
    busybox poweroff -f
fi

printf '#!/bin/sh\nexec /sbin/modprobe -d %s "$@"\n' "$modtree" > /run/modprobe
chmod 755 /run/modprobe
echo /run/modprobe > /proc/sys/kernel/modprobe

ip link set lo up
hostname vcan-vm
# Socket receive buffers of 8 MiB (the kernel's default is 208 KiB, about 200 CAN FD
# frames): Python runs 25-40x slower here and a reader starved for seconds by a busy
# host then catches up instead of losing frames (seen: `rins-host monitor` lost 109 of
# 6940 ImuFd frames in two stalls at load 18 while candump logged every one).
echo 8388608 > /proc/sys/net/core/rmem_default
echo 8388608 > /proc/sys/net/core/rmem_max

# numba: the cache warm-numba-cache.sh made on the host, if the job share has one.
export HOME=/tmp RINS_OUT=/tmp/job PYTHONDONTWRITEBYTECODE=1 MPLCONFIGDIR=/tmp/mpl \
    NUMBA_CACHE_DIR=/tmp/job/numba-cache NUMBA_CPU_NAME=generic TERM=dumb
if [ -f /tmp/job/job.sh ]; then
    sh /tmp/job/job.sh > /tmp/job/job.log 2>&1
    finish $?
else
    echo "guest: no job.sh in the job share"
    finish 127
fi

#!/bin/bash
# Inside the VM that tests/bench/run boots: unpack the runtime into a tmpfs, bring up
# vcan, run the command, hand its exit code and files back through the shared OUT dir.
#
#   guest.sh OUT IFACE COMMAND...     (COMMAND's "python" is the unpacked interpreter)
#
# What it is doing goes to OUT/progress, one line per stage (and, from the bench's
# conftest, per test), which the host prints as it comes: the VM's console does not
# reach the host on every machine. The command's exit code is written to OUT/rc as soon
# as the command ends, before the tests' files are copied back, so that a host whose
# timeout fires during the copy still has the result.
set -u
OUT=$1
IFACE=$2
IFACE2=${QV_VCAN2:-vcan1}  # the dual-bus drill's second bus
shift 2
Q=/run/quadvote
P="$OUT/progress"
now() { date +%s.%N; }
t0=$(now)
say() { awk -v a="$t0" -v b="$(now)" -v m="$*" 'BEGIN { printf "[guest %4.0f s] %s\n", b - a, m }' >>"$P"; }

say "booted; unpacking the runtime ($(du -m "$OUT/stage.tar" | cut -f1) MiB) into a tmpfs"
mkdir -p "$Q" && mount -t tmpfs -o size=1500m quadvote "$Q" || { say "cannot mount a tmpfs"; exit 1; }
tar -xf "$OUT/stage.tar" -C "$Q" || { say "cannot unpack the runtime"; exit 1; }
t1=$(now)
say "unpacked; bringing up $IFACE and $IFACE2 (modprobe vcan, can-gw)"
modprobe vcan && modprobe can-gw || { say "modprobe vcan/can-gw failed"; exit 1; }
for i in "$IFACE" "$IFACE2"; do
    ip link add dev "$i" type vcan && ip link set up "$i" || { say "no $i"; exit 1; }
done

export PATH="$Q/py/bin:$PATH" LD_LIBRARY_PATH="$Q/py/lib" PYTHONPATH="$Q/repo" \
    QV_VCAN="$IFACE" QV_VCAN2="$IFACE2" QV_IN_VM=1 HOME="$Q/home" TMPDIR="$Q/tmp" QV_BENCH_PROGRESS="$P" \
    PYTHONUNBUFFERED=1
unset PYTHONDONTWRITEBYTECODE  # compile once into the tmpfs, not on every import
mkdir -p "$HOME" "$TMPDIR"
cd "$Q/repo" || exit 1
args=()
for a in "$@"; do
    args+=("$a")
done
[ "${args[0]}" = python ] && args[0]="$Q/py/bin/python3"
if [ "${args[1]:-}" = -m ] && [ "${args[2]:-}" = pytest ]; then
    args+=("--basetemp=$Q/tmp/pytest" "--junitxml=$OUT/junit.xml")
fi
t2=$(now)
say "running: $*"
"${args[@]}" >"$OUT/pytest.log" 2>&1
rc=$?
t3=$(now)
echo "$rc" >"$OUT/rc"
awk -v a="$t0" -v b="$t1" -v c="$t2" -v d="$t3" 'BEGIN {
    printf "unpack %.0f s, vcan up %.0f s, command %.0f s\n", b - a, c - b, d - c }' >"$OUT/timing"
say "the command exited $rc; copying the tests' files back"
# the tests' files (captures, daemon logs, records); tar leaves the notify sockets out
if [ -d "$Q/tmp/pytest" ]; then
    mkdir -p "$OUT/files" && tar -C "$Q/tmp/pytest" -cf - . 2>/dev/null | tar -C "$OUT/files" -xf -
fi
say "done"
touch "$OUT/copied"

# shellcheck shell=sh
# Helpers for the scripts/hil cases, sourced before each case file.  Plain
# busybox sh (also runs under bash for --native).  Environment:
#   HIL_IF     the vcan interface (vcan0)
#   HIL_OUT    this case's folder; every file in it comes back to the host
#              as target/hil-results/CASE/FILE
#   HIL_INPUT  the input logs made by scripts/hil-lib/gen-inputs
#   EPB        the epb-estimator binary; HIL_CONFIG its --config ("" = bundled)
#   HIL_CASE   the case's name
#   HIL_IP     iproute2's ip, by full path
# A case exits 0 (pass), 77 (skip) or anything else (fail); a line
# `RESULT: text` in its output becomes the detail of its result line.
# shellcheck disable=SC3028  # EPOCHREALTIME: busybox ash and bash have it

SKIP=77

say() { echo "$*"; }
pass() { echo "RESULT: $*"; exit 0; }
fail() { echo "RESULT: $*"; exit 1; }
skip() { echo "RESULT: SKIP: $*"; exit $SKIP; }

# Microseconds since the epoch.  busybox ash and bash both keep
# $EPOCHREALTIME (sec.usec, gettimeofday); busybox's `date` has no %N and
# /proc/uptime only 10 ms.  Reading the variable costs no fork, so time
# stamps taken as `t=$EPOCHREALTIME` around a command measure only that.
us_of() { # us_of SEC.USEC -> microseconds
  echo "${1%[.,]*}${1#*[.,]}"
}
now_us() { us_of "$EPOCHREALTIME"; }
ms_between() { # ms_between T0 T1 (both sec.usec) -> milliseconds, 1 decimal
  awk -v a="$1" -v b="$2" 'BEGIN{printf "%.1f", (b - a) * 1000}'
}

# Background processes are recorded so that run-cases can end exactly
# those (and no others) if the case dies half way.
track() { echo "$1" >>"$HIL_OUT/.pids"; }

# capture_start FILE [FILTER]: candump -L on $HIL_IF (FILTER as candump's
# `id:mask`, e.g. 80000000:80000000 for extended frames only); sets CAP_PID.
# CAP_OPTS, when set (even empty), replaces candump's options (words); unset, "-r 4194304"
# gives the witness a 4 MiB receive buffer (the emulated arm64 guest's
# candump fell behind floods with the default one, and the case failed on
# the frames the capture, not the daemon, missed). "-d -r 4194304" also
# reports the frames its socket dropped (DROPCOUNT lines).
capture_start() {
  _f=$1
  _spec=$HIL_IF${2:+,$2}
  # shellcheck disable=SC2086 # CAP_OPTS: words
  candump -L ${CAP_OPTS--r 4194304} "$_spec" >"$_f" 2>"$_f.err" &
  CAP_PID=$!
  track "$CAP_PID"
  _dif=$HIL_IF
  [ "$_dif" = any ] && _dif=${CAP_DRAIN_IF:-vcan0}
  echo "$_dif $_f" >"$HIL_OUT/.cap.$CAP_PID"
  sleep "${CAP_SETTLE:-0.3}"
  kill -0 "$CAP_PID" 2>/dev/null || { say "candump $_spec failed: $(cat "$_f.err")"; return 1; }
  [ -s "$_f.err" ] || rm -f "$_f.err"
}
# capture_stop PID: drains the capture, then stops candump (it flushes and
# exits on SIGTERM, but does not read what its socket still holds).  The
# drain: a marker frame (CAP_MARK, an extended ID no daemon reads or sends)
# is sent on the capture's interface and candump is stopped once the
# marker is in its file, so every frame on the bus before it is too; the
# marker line is then taken out.  A starved witness (candump runs at the
# normal priority, below the daemon's three realtime threads; in the
# emulated arm64 guest on a busy host it fell almost a second behind) so
# loses nothing at its end.  Waits up to CAP_DRAIN_S (10 s), then stops it
# anyway; an interface that is gone has nothing left to drain.  A capture
# on `any` (HIL_IF=any capture_start) is drained through CAP_DRAIN_IF
# (vcan0): its socket takes every interface's frames in one queue.
CAP_MARK=1FFFFFFE#E5E5E5E5E5E5E5E5
capture_stop() {
  if [ -f "$HIL_OUT/.cap.$1" ] && kill -0 "$1" 2>/dev/null; then
    read -r _cif _cf <"$HIL_OUT/.cap.$1"
    if cansend "$_cif" "$CAP_MARK" 2>/dev/null; then
      _n=0
      while ! grep -q " ${CAP_MARK}\$" "$_cf" 2>/dev/null; do
        _n=$((_n + 1))
        [ "$_n" -gt $((${CAP_DRAIN_S:-10} * 20)) ] && { say "capture on $_cif: marker not seen in ${CAP_DRAIN_S:-10} s"; break; }
        kill -0 "$1" 2>/dev/null || break
        sleep 0.05
      done
    fi
  fi
  kill "$1" 2>/dev/null
  wait "$1" 2>/dev/null
  if [ -f "$HIL_OUT/.cap.$1" ]; then
    read -r _cif _cf <"$HIL_OUT/.cap.$1"
    rm -f "$HIL_OUT/.cap.$1"
    grep -v " ${CAP_MARK}\$" "$_cf" >"$_cf.tmp" 2>/dev/null
    mv "$_cf.tmp" "$_cf"
  fi
  return 0
}

# capture_of ANY IF OUT: the lines of interface IF in the capture ANY (one
# made on `any`) written to OUT.  A witness for an interface that does not
# exist yet, or is re-created, is started on `any` before the interface
# comes: a candump started once the link is up began, in a starved guest,
# to listen only about a second later and missed the daemon's first
# frames there.
capture_of() { awk -v i="$2" '/^\(/ && $2 == i' "$1" >"$3"; }

# play LOG [canplayer options]: replay a candump -L log on $HIL_IF,
# whatever interface name the log carries, with its own timing.
# (In the background use canplayer itself, so that $! is canplayer's pid.)
log_iface() { awk '/^\(/ {print $2; exit}' "$1"; }
play() {
  _log=$1
  shift
  canplayer "$@" -I "$_log" "$HIL_IF=$(log_iface "$_log")"
}

# Frame helpers on candump -L text: `(sec.usec) iface ID#DATA`.
frames() { grep -c '^(' "$1" 2>/dev/null || true; }
ids_of() { awk '/^\(/ {split($3, a, "#"); print a[1]}' "$@" | sort -u; }
# foreign CAPTURE INPUT...: the lines of CAPTURE whose ID is in no INPUT
# (with the inputs of a case, that is what the daemon sent)
foreign() {
  _cap=$1
  shift
  awk -v cap="$_cap" 'FILENAME != cap {split($3, a, "#"); seen[a[1]] = 1; next}
    /^\(/ {split($3, a, "#"); if (!(a[1] in seen)) print}' "$@" "$_cap"
}
# own CAPTURE INPUT...: the lines of CAPTURE whose ID is in an INPUT
own() {
  _cap=$1
  shift
  awk -v cap="$_cap" 'FILENAME != cap {split($3, a, "#"); seen[a[1]] = 1; next}
    /^\(/ {split($3, a, "#"); if (a[1] in seen) print}' "$@" "$_cap"
}
# wait_frames FILE N SECONDS: until FILE holds N frames; fails on time-out
wait_frames() {
  _n=0
  while [ "$_n" -lt $(($3 * 10)) ]; do
    [ "$(frames "$1")" -ge "$2" ] && return 0
    sleep 0.1
    _n=$((_n + 1))
  done
  return 1
}
# wait_foreign FILE SECONDS INPUT...: until FILE holds a frame that is in
# no INPUT (the daemon is sending)
wait_foreign() {
  _file=$1 _secs=$2
  shift 2
  _n=0
  while [ "$_n" -lt $((_secs * 10)) ]; do
    [ -n "$(foreign "$_file" "$@" | head -n1)" ] && return 0
    sleep 0.1
    _n=$((_n + 1))
  done
  return 1
}

# The daemon.
need_daemon() {
  [ -x "$EPB" ] || skip "no daemon binary ($EPB)"
  # a stub main() exits 0 on anything: insist on the option we use
  "$EPB" run --help 2>&1 | grep -q -- --interface ||
    skip "'epb-estimator run --help' names no --interface: the daemon is not there yet"
}
# daemon_start [ARGS...]: `epb-estimator run --interface $HIL_IF [--config]
# ARGS` in the background, output in $HIL_OUT/daemon.log; sets DAEMON_PID
daemon_start() {
  if [ -n "${HIL_CONFIG:-}" ]; then set -- --config "$HIL_CONFIG" "$@"; fi
  echo "+ epb-estimator run --interface $HIL_IF $*" >>"$HIL_OUT/daemon.log"
  "$EPB" run --interface "$HIL_IF" "$@" >>"$HIL_OUT/daemon.log" 2>&1 &
  DAEMON_PID=$!
  track "$DAEMON_PID"
}
daemon_alive() { kill -0 "$DAEMON_PID" 2>/dev/null; }
# daemon_stop [SIGNAL]: signal, wait; sets STOP_RC and STOP_MS (from the
# kill to the end of wait, no fork in between)
daemon_stop() {
  _t0=$EPOCHREALTIME
  kill -"${1:-TERM}" "$DAEMON_PID"
  wait "$DAEMON_PID"
  STOP_RC=$?
  _t1=$EPOCHREALTIME
  STOP_MS=$(ms_between "$_t0" "$_t1")
  echo "+ stopped by SIG${1:-TERM}: status $STOP_RC after $STOP_MS ms (kill at $_t0, wait ended at $_t1, epoch s)" >>"$HIL_OUT/daemon.log"
}

# The interface.
# iproute2's ip by its full path ($HIL_IP): busybox sh prefers its applets
vcan_del() { "$HIL_IP" link del "$HIL_IF"; }
# vcan_add: creates $HIL_IF and sets it up; VCAN_T_UP and VCAN_T_UP_DONE
# are the times (sec.usec) just before `ip link set up` and when it had
# returned: the link came up between the two. In the emulated arm64 guest
# that one command took up to 850 ms (exec and dynamic linking under TCG,
# at the normal priority beside the daemon's realtime threads), and the
# daemon's first frames came before the shell had seen it return.
vcan_add() { vcan_up "$HIL_IF"; }
vcan_up() { # vcan_up IF: vcan_add for interface IF
  "$HIL_IP" link add dev "$1" type vcan || return 1
  VCAN_T_UP=$EPOCHREALTIME
  "$HIL_IP" link set up "$1" || return 1
  VCAN_T_UP_DONE=$EPOCHREALTIME
}
# resume_gap FIRST: how long after the link came up (vcan_up) the frame
# stamped FIRST (sec.usec) came, as bounds: GAP_MS from `ip link set up`'s
# return (the most it can have been less), GAP_HI_MS from its start; the
# cases hold GAP_MS to their limit and report both, with GAP_TEXT.
resume_gap() {
  GAP_MS=$(ms_between "$VCAN_T_UP_DONE" "$1")
  GAP_HI_MS=$(ms_between "$VCAN_T_UP" "$1")
  GAP_TEXT="$GAP_MS ms after \`ip link set up\` returned ($GAP_HI_MS ms after it began)"
}
tx_packets() { cat "/sys/class/net/$HIL_IF/statistics/tx_packets"; }
# dropcount CAPTURE: the frames candump -d says its socket dropped (0 if none)
dropcount() { awk '/^DROPCOUNT/ {n = $NF + 0} END {print n + 0}' "$1"; }

# A key=value line for the host side ($HIL_OUT/meta.txt).
meta() { echo "$1=$2" >>"$HIL_OUT/meta.txt"; }

# config_abs BASE: the config BASE on stdout with the paths of its
# `dbc = [...]` made absolute (a relative one is relative to BASE's folder),
# so that a case can write a variant of it anywhere.
config_abs() {
  _dir=$(cd "$(dirname "$1")" && pwd)
  awk -v dir="$_dir" '
    /^dbc *= *\[/ {
      line = $0; out = ""
      while (match(line, /"[^"]*"/)) {
        p = substr(line, RSTART + 1, RLENGTH - 2)
        if (p !~ /^\//) p = dir "/" p
        out = out (out == "" ? "" : ", ") "\"" p "\""
        line = substr(line, RSTART + RLENGTH)
      }
      print "dbc = [" out "]"; next
    }
    { print }' "$1"
}

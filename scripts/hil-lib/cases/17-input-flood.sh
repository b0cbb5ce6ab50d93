# shellcheck shell=sh disable=SC3028
# (h) The receive path under a flood of input-like frames: with
# input_source_address = 0x2D, canplayer floods vcan0 at a defined rate,
# HIL_T_FLOOD_RATE frames/s (input-flood.log is stamped at it; scripts/hil
# sets it per guest), half of them the input PGN from source address 0x30
# (the kernel filter must drop them) and half the input ID itself with
# wrong CRCs (the daemon must reject and count every one), while the
# apply-release scenario plays. candump is the witness of what was on the
# bus: it takes every frame but the SA 0x30 ones (filtered in its kernel
# socket, as the daemon's are) and reports the frames its socket dropped
# (-d); a capture that lost any fails the case, as does a flood below 200
# frames/s, twice the input's own rate, on the host side (the checks would
# not be of a flood); below half its rate it is said, not failed.
# The host side checks the 10 ms cadence, the estimates against `replay`
# of the good input frames (within 3 kPa), every good input frame
# captured, and EPBE_RejectedFrames equal to the bad frames captured.
need_daemon
in=$HIL_INPUT/scenario-apply-release.log
flood=$HIL_INPUT/input-flood.log
rate=${HIL_T_FLOOD_RATE:-1000}
cfg=$HIL_OUT/flood.toml
cat >"$cfg" <<TOML
[can]
dbc = ["/hil/repo/dbc/epb-estimator.dbc"]
[[channels]]
name = "rear_axle"
input_match = "pgn"
input_source_address = 0x2D
input_counter_signal = "EPB_Counter"
input_checksum_signal = "EPB_Checksum"
TOML
cap=$HIL_OUT/capture.log
CAP_OPTS="-d -r 4194304" capture_start "$cap" 18FF1030~1FFFFFFF || fail "candump did not start"
c=$CAP_PID
daemon_start --config "$cfg"
wait_foreign "$cap" 10 "$in" "$flood" || fail "the daemon sent nothing within 10 s"
tx0=$(tx_packets)
t0=$EPOCHREALTIME
# At the log's stamps (no -t): canplayer sends what is due, sleeps 1 ms.
canplayer -I "$flood" "$HIL_IF=can0" &
g=$!
track "$g"
sleep 0.5
kill -0 "$g" 2>/dev/null || fail "canplayer (flood) did not run"
play "$in" || fail "canplayer failed"
sleep 0.3
kill "$g"
wait "$g" 2>/dev/null
t1=$EPOCHREALTIME
tx1=$(tx_packets)
sleep 1.2
daemon_alive || fail "the daemon died under the flood"
daemon_stop TERM
capture_stop "$c"
[ "$STOP_RC" = 0 ] || fail "exit status $STOP_RC after SIGTERM"
# The flood's frames: all sent in the window less the scenario's and the
# daemon's (the capture's frames of neither log, stamped in the window).
n_in=$(frames "$in")
n_daemon=$(foreign "$cap" "$in" "$flood" |
  awk -v a="$t0" -v b="$t1" '{s = substr($1, 2, length($1) - 2); if (s + 0 >= a + 0 && s + 0 <= b + 0) n++} END {print n + 0}')
n_flood=$((tx1 - tx0 - n_in - n_daemon))
# (over the whole window, the player's start and end included: the host
# side takes the span of its frames on the bus)
window=$(awk -v n="$n_flood" -v a="$t0" -v b="$t1" 'BEGIN{printf "%d", n / (b - a)}')
dropped=$(dropcount "$cap")
meta flood_rate_wanted "$rate"
meta flood_rate_window "$window"
meta flood_frames "$n_flood"
meta capture_dropped "$dropped"
[ "$dropped" = 0 ] || fail "candump's socket dropped $dropped frames: the capture no longer tells what was on the bus (flood $window/s)"
pass "flood of $n_flood frames ($rate/s wanted, $window/s over the window); $(frames "$cap") captured, none dropped (checked on the host)"

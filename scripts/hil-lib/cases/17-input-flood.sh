# shellcheck shell=sh disable=SC3028
# (h) The receive path under a flood of input-like frames (issue 9): with
# input_source_address = 0x2D, canplayer floods vcan0 as fast as it takes
# with the input PGN from source address 0x30 (the kernel filter must drop
# it) and the input ID itself with wrong CRCs (the daemon must reject and
# count them), while the apply-release scenario plays. The host side
# checks the 10 ms cadence, the estimates against `replay` of the good
# input frames (within 3 kPa) and the counts.
need_daemon
in=$HIL_INPUT/scenario-apply-release.log
flood=$HIL_INPUT/input-flood.log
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
capture_start "$cap" 80000000:80000000 || fail "candump did not start"
c=$CAP_PID
daemon_start --config "$cfg"
wait_foreign "$cap" 10 "$in" "$flood" || fail "the daemon sent nothing within 10 s"
tx0=$(tx_packets)
t0=$EPOCHREALTIME
# One player: about 1400 frames/s in the emulated one-CPU guest. Four
# reach about 2100/s but saturate that CPU: candump then loses input
# frames and the capture no longer tells what the daemon received.
gs=""
for _ in 1; do
  canplayer -t -g 0 -l i -I "$flood" "$HIL_IF=can0" &
  track "$!"
  gs="$gs $!"
done
sleep 0.5
for g in $gs; do kill -0 "$g" 2>/dev/null || fail "canplayer (flood) did not run"; done
play "$in" || fail "canplayer failed"
sleep 0.3
for g in $gs; do kill "$g"; wait "$g" 2>/dev/null; done
t1=$EPOCHREALTIME
tx1=$(tx_packets)
meta flood_rate "$(awk -v n="$((tx1 - tx0))" -v a="$t0" -v b="$t1" 'BEGIN{printf "%d", n / (b - a)}')"
sleep 1.2
daemon_alive || fail "the daemon died under the flood"
daemon_stop TERM
capture_stop "$c"
[ "$STOP_RC" = 0 ] || fail "exit status $STOP_RC after SIGTERM"
meta flood_and_input_frames "$((tx1 - tx0))"
pass "$((tx1 - tx0)) frames sent during the flood ($(grep flood_rate "$HIL_OUT/meta.txt" | cut -d= -f2)/s); $(frames "$cap") captured (checked on the host)"

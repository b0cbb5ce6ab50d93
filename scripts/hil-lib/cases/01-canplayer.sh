# shellcheck shell=sh disable=SC3028
# Smoke, no daemon: canplayer replays a generated candump -L log (EPB
# frames every 10 ms plus other traffic) into vcan0 while candump captures
# it; the capture must hold every frame in order, with the log's timing.
in=$HIL_INPUT/smoke.log
capture_start "$HIL_OUT/capture.log" || fail "candump did not start"
t0=$EPOCHREALTIME
play "$in" || fail "canplayer failed"
t1=$EPOCHREALTIME
sleep 0.3
capture_stop "$CAP_PID"
n_in=$(frames "$in")
n_cap=$(frames "$HIL_OUT/capture.log")
awk '/^\(/ {print $3}' "$in" >"$HIL_OUT/want.txt"
awk '/^\(/ {print $3}' "$HIL_OUT/capture.log" >"$HIL_OUT/got.txt"
cmp -s "$HIL_OUT/want.txt" "$HIL_OUT/got.txt" ||
  fail "capture differs from the log ($n_cap of $n_in frames; first difference: $(diff "$HIL_OUT/want.txt" "$HIL_OUT/got.txt" | sed -n 2p))"
rm -f "$HIL_OUT/want.txt" "$HIL_OUT/got.txt"
# timing: the capture's span against the log's span
span() { awk '/^\(/ {t = substr($1, 2, length($1) - 2); if (n++ == 0) a = t; b = t} END {printf "%.3f", b - a}' "$1"; }
s_in=$(span "$in")
s_cap=$(span "$HIL_OUT/capture.log")
ok=$(awk -v a="$s_in" -v b="$s_cap" 'BEGIN{print (b > a * 0.9 && b < a * 1.1 + 0.2) ? 1 : 0}')
[ "$ok" = 1 ] || fail "timing: log spans ${s_in}s, capture ${s_cap}s"
pass "$n_cap/$n_in frames in order; span ${s_cap}s vs ${s_in}s in the log; canplayer took $(ms_between "$t0" "$t1") ms"

# shellcheck shell=sh disable=SC3028
# A brake controller's clamp force request on vcan0: the channel
# has `request_message = "EPBC_Request"` (the bundled config or --config's,
# written to $HIL_OUT with absolute DBC paths), the input log carries
# EPBC_Request every 20 ms from 1.0 s to 4.0 s (2500 N, then withdrawn).
# The daemon answers in EPBE_Command (0x0CFF3580) every 10 ms; the host
# side checks, with cantools, the answers while the request is fresh and
# "not available" outside, and that `replay` of the daemon's --record
# gives the EPBE_Command frames the run sent.
need_daemon
base=${HIL_CONFIG:-/hil/repo/config/epb-estimator.toml}
[ -f "$base" ] || skip "no base config $base"
cfg=$HIL_OUT/graduated.toml
config_abs "$base" | awk '
  /^ *request_message *=/ { next }
  { print }
  /^\[\[channels\]\]/ { inch = 1 }
  inch && !done && /^name *= *"/ { print "request_message = \"EPBC_Request\""; done = 1 }
' >"$cfg"
if ! "$EPB" check-config --config "$cfg" >"$HIL_OUT/check.txt" 2>&1; then
  grep -q 'unknown key `request_message`' "$HIL_OUT/check.txt" &&
    skip "the daemon knows no request_message: $(tail -n1 "$HIL_OUT/check.txt")"
  fail "check-config refuses the request config: $(tail -n1 "$HIL_OUT/check.txt")"
fi
grep -q "sends   EPBE_Command" "$HIL_OUT/check.txt" || fail "check-config shows no EPBE_Command"
in=$HIL_INPUT/graduated.log
cap_log=$HIL_OUT/capture.log
capture_start "$cap_log" || fail "candump did not start"
c=$CAP_PID
_keep=${HIL_CONFIG:-}
HIL_CONFIG=$cfg
daemon_start --record "$HIL_OUT/recorded.log"
HIL_CONFIG=$_keep
wait_foreign "$cap_log" 10 "$in" || fail "the daemon sent nothing within 10 s"
play "$in" || fail "canplayer failed"
sleep 0.3
daemon_stop TERM
capture_stop "$c"
[ "$STOP_RC" = 0 ] || fail "exit status $STOP_RC after SIGTERM"
n=$(grep -c ' 0CFF3580#' "$cap_log" || true)
[ "$n" -gt 100 ] || fail "only $n EPBE_Command frames captured"
pass "$n EPBE_Command frames"

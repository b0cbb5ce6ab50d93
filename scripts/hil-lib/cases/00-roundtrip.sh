# shellcheck shell=sh disable=SC3028
# Smoke, no daemon: cansend -> candump on vcan0, a standard and an
# extended frame, captured in order with their data.
capture_start "$HIL_OUT/capture.log" || fail "candump did not start"
cansend "$HIL_IF" 123#DEADBEEF || fail "cansend 11-bit failed"
cansend "$HIL_IF" 18FF1027#0102030405060708 || fail "cansend 29-bit failed"
cansend "$HIL_IF" 0CF00400#R || fail "cansend RTR failed"
sleep 0.3
capture_stop "$CAP_PID"
cat "$HIL_OUT/capture.log"
got=$(awk '{print $3}' "$HIL_OUT/capture.log" | tr '\n' ' ')
want="123#DEADBEEF 18FF1027#0102030405060708 0CF00400#R "
[ "$got" = "$want" ] || fail "captured '$got', want '$want'"
pass "3 frames sent and captured"

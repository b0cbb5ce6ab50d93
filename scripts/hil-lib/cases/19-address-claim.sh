# shellcheck shell=sh disable=SC3028
# (i) J1939 address claim (SAE J1939-81) against cansend's crafted frames:
# the daemon's Address Claimed comes before its first estimate and at
# least 250 ms ahead of it; a Request for Address Claimed is answered; a
# contending claim with a higher NAME is answered with ours; a claim with
# our own NAME from another address (two units with one identity) is
# logged once, as a warning, and changes nothing; one with a
# lower NAME takes the address: Cannot Claim Address within 250 ms and no
# estimate from the address after that; a Request for Address Claimed is
# then answered with Cannot Claim Address (after a pseudo-random 0-153 ms,
# its delay recorded, not checked).  Then, arbitrary-address-capable:
# the lower NAME moves the daemon to the next address, whose estimates
# follow 250 ms after its new claim.
need_daemon
in=$HIL_INPUT/sigterm.log
lim=${HIL_T_CLAIM_MS:-250}
slack=${HIL_T_CLAIM_SLACK_MS:-150} # answer latency allowed under TCG

# NAME 0x... of the claim check-config prints -> the 16 hex digits of its
# 8 data bytes (little-endian), as candump shows them
name_hex() {
  "$EPB" check-config ${HIL_CONFIG:+--config "$HIL_CONFIG"} |
    sed -n 's/.*with NAME 0x\([0-9A-F]*\).*/\1/p' | head -n1 |
    awk '{s = ""; for (i = 15; i >= 1; i -= 2) s = s substr($0, i, 2); print s}'
}
# first_after CAPTURE ID DATA T: the stamp of the first ID#DATA after T ("" if none)
first_after() {
  awk -v id="$2" -v d="$3" -v t="$4" '/^\(/ {
      s = substr($1, 2, length($1) - 2); split($3, a, "#")
      if (a[1] == id && (d == "" || a[2] == d) && s + 0 > t + 0) { print s; exit } }' "$1"
}
# last_estimate CAPTURE SA: the stamp of the last estimate frame from SA
last_estimate() {
  awk -v sa="$2" '/^\(/ { split($3, a, "#")
      if (a[1] == "0CFF30" sa || a[1] == "0CFF31" sa || a[1] == "18FF32" sa || a[1] == "18FF33" sa)
        s = substr($1, 2, length($1) - 2) } END { print s }' "$1"
}

ours=$(name_hex)
[ ${#ours} = 16 ] || fail "check-config shows no claim (is [j1939] address_claim on?)"
cap=$HIL_OUT/capture.log
capture_start "$cap" || fail "candump did not start"
c=$CAP_PID
canplayer -I "$in" "$HIL_IF=$(log_iface "$in")" &
p=$!
track "$p"
t_start=$EPOCHREALTIME
daemon_start
wait_frames "$cap" 1 5 || true
sleep 1.2
daemon_alive || fail "the daemon died"
t_req=$EPOCHREALTIME
cansend "$HIL_IF" 18EA80F9#00EE00
sleep 0.4
t_high=$EPOCHREALTIME
cansend "$HIL_IF" 18EEFF80#FFFFFFFFFFFFFFFF
sleep 0.4
t_same=$EPOCHREALTIME
cansend "$HIL_IF" "18EEFF90#$ours"
cansend "$HIL_IF" "18EEFF90#$ours"
sleep 0.4
t_low=$EPOCHREALTIME
cansend "$HIL_IF" 18EEFF80#0000000000000001
sleep 1
t_req2=$EPOCHREALTIME
cansend "$HIL_IF" 18EAFFF9#00EE00
sleep 0.5
daemon_stop TERM
capture_stop "$c"

# The crafted frames' own stamps on the bus (cansend's start under TCG can
# take longer than the budgets measured here).
t_req=$(first_after "$cap" 18EA80F9 "" "$t_req")
t_high=$(first_after "$cap" 18EEFF80 FFFFFFFFFFFFFFFF "$t_high")
t_low=$(first_after "$cap" 18EEFF80 0000000000000001 "$t_low")
t_req2=$(first_after "$cap" 18EAFFF9 "" "$t_req2")
[ -n "$t_req" ] && [ -n "$t_high" ] && [ -n "$t_low" ] && [ -n "$t_req2" ] || fail "candump missed a crafted frame"
claim=$(first_after "$cap" 18EEFF80 "$ours" "$t_start")
est=$(first_after "$cap" 0CFF3080 "" "$t_start")
[ -n "$claim" ] || fail "no Address Claimed 18EEFF80#$ours from the daemon"
[ -n "$est" ] || fail "no estimate 0CFF3080 from the daemon"
lead=$(ms_between "$claim" "$est")
meta claim_lead_ms "$lead"
awk -v l="$lead" -v lim="$lim" 'BEGIN{exit !(l >= lim)}' ||
  fail "the first estimate came $lead ms after the claim (at least $lim ms)"
answer=$(first_after "$cap" 18EEFF80 "$ours" "$t_req")
[ -n "$answer" ] || fail "the Request for Address Claimed was not answered"
a_ms=$(ms_between "$t_req" "$answer")
reclaim=$(first_after "$cap" 18EEFF80 "$ours" "$t_high")
[ -n "$reclaim" ] || fail "a higher NAME's claim was not answered with ours"
r_ms=$(ms_between "$t_high" "$reclaim")
cannot=$(first_after "$cap" 18EEFFFE "$ours" "$t_low")
[ -n "$cannot" ] || fail "no Cannot Claim Address after a lower NAME's claim"
c_ms=$(ms_between "$t_low" "$cannot")
cannot2=$(first_after "$cap" 18EEFFFE "$ours" "$t_req2")
[ -n "$cannot2" ] || fail "without an address, a Request for Address Claimed was not answered with Cannot Claim"
c2_ms=$(ms_between "$t_req2" "$cannot2")
last=$(last_estimate "$cap" 80)
quiet_ms=$(ms_between "$t_low" "$last")
meta request_answer_ms "$a_ms"
meta higher_answer_ms "$r_ms"
meta cannot_claim_ms "$c_ms"
meta cannot_claim_answer_ms "$c2_ms"
meta last_estimate_after_lower_ms "$quiet_ms"
awk -v q="$quiet_ms" -v lim="$lim" 'BEGIN{exit !(q <= lim)}' ||
  fail "estimates from 0x80 went on $quiet_ms ms after a lower NAME took it (at most $lim ms)"
awk -v c="$c_ms" -v lim="$lim" 'BEGIN{exit !(c <= lim)}' ||
  fail "Cannot Claim Address came $c_ms ms after the lower NAME's claim (at most $lim ms)"
for t in "$a_ms" "$r_ms"; do
  awk -v t="$t" -v s="$slack" 'BEGIN{exit !(t <= s)}' || fail "an answer took $t ms (at most $slack ms)"
done
grep -q "Cannot Claim" "$HIL_OUT/daemon.log" || fail "the daemon's log does not say Cannot Claim"
same=$(grep -c "WARN.*share one identity" "$HIL_OUT/daemon.log")
[ "$same" = 1 ] || fail "our own NAME claimed from 0x90 twice: $same warnings in the daemon's log (want 1)"
t_same=$(first_after "$cap" 18EEFF90 "$ours" "$t_same")
[ -n "$t_same" ] || fail "candump missed the claim with our NAME from 0x90"
kept=$(awk -v a="$t_same" -v b="$t_low" '/^\(/ { s = substr($1, 2, length($1) - 2)
    if ($3 ~ /^0CFF3080#/ && s + 0 > a + 0 && s + 0 < b + 0) n++ } END { print n + 0 }' "$cap")
[ "$kept" -gt 0 ] || fail "no estimate from 0x80 between our own NAME from 0x90 and the lower NAME's claim"

# Arbitrary-address-capable: the lower NAME moves it to 0x81.
cap2=$HIL_OUT/capture-move.log
capture_start "$cap2" || fail "candump did not start"
c=$CAP_PID
export EPB_ESTIMATOR__J1939__ARBITRARY_ADDRESS_CAPABLE=true
ours2=$(name_hex)
daemon_start
sleep 1.2
t_low2=$EPOCHREALTIME
cansend "$HIL_IF" 18EEFF80#0000000000000001
sleep 1
daemon_stop TERM
unset EPB_ESTIMATOR__J1939__ARBITRARY_ADDRESS_CAPABLE
kill "$p" 2>/dev/null
wait "$p" 2>/dev/null
capture_stop "$c"
t_low2=$(first_after "$cap2" 18EEFF80 0000000000000001 "$t_low2")
[ -n "$t_low2" ] || fail "candump missed the crafted claim"
moved=$(first_after "$cap2" 18EEFF81 "$ours2" "$t_low2")
[ -n "$moved" ] || fail "an arbitrary-address-capable daemon did not claim 0x81 after losing 0x80"
est81=$(first_after "$cap2" 0CFF3081 "" "$t_low2")
[ -n "$est81" ] || fail "no estimates from 0x81 after the move"
lead81=$(ms_between "$moved" "$est81")
last80=$(last_estimate "$cap2" 80)
q80=$(ms_between "$t_low2" "$last80")
meta move_lead_ms "$lead81"
awk -v l="$lead81" -v lim="$lim" 'BEGIN{exit !(l >= lim)}' ||
  fail "estimates from 0x81 came $lead81 ms after its claim (at least $lim ms)"
awk -v q="$q80" -v lim="$lim" 'BEGIN{exit !(q <= lim)}' ||
  fail "estimates from 0x80 went on $q80 ms after the move"
pass "claim $lead ms before the first estimate; request answered in $a_ms ms, higher NAME in $r_ms ms; our NAME from 0x90 warned once; \
lower NAME: Cannot Claim in $c_ms ms, last estimate $quiet_ms ms after, a request then answered with Cannot Claim \
in $c2_ms ms (a pseudo-random 0-153 ms); moved to 0x81, estimates $lead81 ms after its claim"

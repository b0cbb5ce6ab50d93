# shellcheck shell=sh disable=SC3028
# Two buses: the channel reads vcan0 and sends on vcan1.
# Configs are the bundled one (or --config's) with `input_interface =
# "vcan0"` and `output_interfaces` in the channel, written to $HIL_OUT
# (the host side rewrites their DBC path and replays with them).
#   a  outputs on vcan1: none of the daemon's frames on vcan0, all on vcan1
#      (host: vcan1's estimates against replay of vcan0's input)
#   b  outputs on vcan0 and vcan1: the same frames on both
#   c  vcan1 deleted and re-created while input flows on vcan0: the daemon
#      lives on, vcan1's frames resume within 1 s of link up (host: never
#      InputLost after, estimates against replay of the whole input)
#   d  `cangw -A -s vcan1 -d vcan0 -e` copies the daemon's frames back to
#      vcan0, declared in the config as [[can.bridges]]: check-config takes
#      it (and refuses, exit 78, a variant whose input is an output's ID);
#      the daemon must not take the copies as input (host: estimates
#      against replay of the real input, EPBE_RejectedFrames 0, status
#      never InputInvalid)
need_daemon
V1=vcan1
base=${HIL_CONFIG:-/hil/repo/config/epb-estimator.toml}
[ -f "$base" ] || skip "no base config $base"

# mkconf OUT OUTPUTS [FROM>TO]: the base config, the channel on vcan0 with
# output_interfaces = [OUTPUTS], DBC paths made absolute, optionally a bridge
mkconf() {
  config_abs "$base" | awk -v outs="$2" -v br="${3:-}" '
    { print }
    /^\[\[channels\]\]/ { inch = 1 }
    inch && !done && /^name *= *"/ {
      print "input_interface = \"vcan0\""
      print "output_interfaces = [" outs "]"
      done = 1
    }
    END {
      if (br != "") {
        split(br, b, ">")
        print ""; print "[[can.bridges]]"; print "from = \"" b[1] "\""; print "to = \"" b[2] "\""
      }
    }' >"$1"
}
cfg_a=$HIL_OUT/two-buses-a.toml
cfg_b=$HIL_OUT/two-buses-b.toml
cfg_d=$HIL_OUT/two-buses-d.toml
mkconf "$cfg_a" '"vcan1"'
mkconf "$cfg_b" '"vcan0", "vcan1"'
mkconf "$cfg_d" '"vcan1"' 'vcan1>vcan0'
if ! "$EPB" check-config --config "$cfg_a" >"$HIL_OUT/check-a.txt" 2>&1; then
  # a daemon without per-channel interfaces knows no such keys: not there yet
  grep -q 'unknown key `\(input_interface\|output_interfaces\)`' "$HIL_OUT/check-a.txt" &&
    skip "the daemon knows no input_interface/output_interfaces: $(tail -n1 "$HIL_OUT/check-a.txt")"
  fail "check-config refuses the two-bus config: $(tail -n1 "$HIL_OUT/check-a.txt")"
fi
grep -q "^bus vcan1" "$HIL_OUT/check-a.txt" || fail "check-config prints no 'bus vcan1' for the two-bus config"

cleanup() {
  command -v cangw >/dev/null && cangw -F 2>/dev/null
  "$HIL_IP" link del "$V1" 2>/dev/null
  return 0
}
trap cleanup EXIT
"$HIL_IP" link del "$V1" 2>/dev/null
"$HIL_IP" link add dev "$V1" type vcan && "$HIL_IP" link set up "$V1" || fail "cannot create $V1"

# cap IF FILE: capture_start on another interface; sets CAP_PID
cap() {
  _keep=$HIL_IF
  HIL_IF=$1
  capture_start "$2"
  _rc=$?
  HIL_IF=$_keep
  return $_rc
}
# start CONFIG [ARGS...]: daemon_start with that config
start() {
  _keep=${HIL_CONFIG:-}
  HIL_CONFIG=$1
  shift
  daemon_start "$@"
  HIL_CONFIG=$_keep
}
# stop_all PHASE PIDS...: the daemon (SIGTERM, must exit 0), then the captures
stop_all() {
  _ph=$1
  shift
  daemon_alive || fail "$_ph: the daemon died"
  daemon_stop TERM
  for _p in "$@"; do capture_stop "$_p"; done
  [ "$STOP_RC" = 0 ] || fail "$_ph: exit status $STOP_RC after SIGTERM"
}
n_foreign() { foreign "$@" | wc -l; }
n_own() { own "$@" | wc -l; }

# ---- a: input on vcan0, outputs on vcan1 only
in=$HIL_INPUT/two-buses.log
c0=$HIL_OUT/a-vcan0.log
c1=$HIL_OUT/a-vcan1.log
cap vcan0 "$c0" || fail "a: candump vcan0 did not start"
p0=$CAP_PID
cap "$V1" "$c1" || fail "a: candump $V1 did not start"
p1=$CAP_PID
start "$cfg_a" --record "$HIL_OUT/a-record.log"
wait_foreign "$c1" 10 "$in" || fail "a: the daemon sent nothing on $V1 within 10 s"
play "$in" || fail "a: canplayer failed"
sleep 0.3
stop_all a "$p0" "$p1"
a_in=$(n_own "$c0" "$in")
a_out0=$(n_foreign "$c0" "$in")
a_in1=$(n_own "$c1" "$in")
a_out1=$(n_foreign "$c1" "$in")
[ "$a_in" = "$(frames "$in")" ] || fail "a: candump caught $a_in of the $(frames "$in") input frames on vcan0"
[ "$a_out0" = 0 ] || fail "a: $a_out0 daemon frames on vcan0 (outputs are on $V1 only): $(foreign "$c0" "$in" | head -n1)"
[ "$a_in1" = 0 ] || fail "a: $a_in1 input frames on $V1"
[ "$a_out1" -gt 0 ] || fail "a: no daemon frames on $V1"
say "a: vcan0 $a_in input frames, 0 daemon frames; $V1 $a_out1 daemon frames"
meta a_out1 "$a_out1"

# ---- b: outputs on both buses
in=$HIL_INPUT/smoke.log
c0=$HIL_OUT/b-vcan0.log
c1=$HIL_OUT/b-vcan1.log
cap vcan0 "$c0" || fail "b: candump vcan0 did not start"
p0=$CAP_PID
cap "$V1" "$c1" || fail "b: candump $V1 did not start"
p1=$CAP_PID
start "$cfg_b"
wait_foreign "$c1" 10 "$in" || fail "b: the daemon sent nothing on $V1 within 10 s"
play "$in" || fail "b: canplayer failed"
sleep 0.3
stop_all b "$p0" "$p1"
b_out0=$(n_foreign "$c0" "$in")
b_out1=$(n_foreign "$c1" "$in")
ids0=$(foreign "$c0" "$in" | ids_of | tr '\n' ' ')
ids1=$(foreign "$c1" "$in" | ids_of | tr '\n' ' ')
[ "$b_out0" -gt 0 ] || fail "b: no daemon frames on vcan0"
[ "$b_out1" -gt 0 ] || fail "b: no daemon frames on $V1"
[ "$ids0" = "$ids1" ] || fail "b: vcan0 carries $ids0, $V1 $ids1"
# (each bus has its own J1939 address claim, and its hold-off ends when
# that bus's does: a few frames more on one than on the other)
d=$((b_out0 - b_out1))
[ "${d#-}" -le $((b_out1 / 20 + 4)) ] || fail "b: $b_out0 daemon frames on vcan0 but $b_out1 on $V1"
say "b: $b_out0 daemon frames on vcan0, $b_out1 on $V1 (IDs $ids1)"
meta b_out0 "$b_out0"
meta b_out1 "$b_out1"

# ---- c: vcan1 deleted and re-created while the input flows on vcan0
in=$HIL_INPUT/two-buses-relink.log
c0=$HIL_OUT/c-vcan0.log
c1=$HIL_OUT/c-vcan1-before.log
c2=$HIL_OUT/c-vcan1-after.log
cap vcan0 "$c0" || fail "c: candump vcan0 did not start"
p0=$CAP_PID
cap "$V1" "$c1" || fail "c: candump $V1 did not start"
p1=$CAP_PID
start "$cfg_a" --record "$HIL_OUT/c-record.log"
wait_foreign "$c1" 10 "$in" || fail "c: the daemon sent nothing on $V1 within 10 s"
canplayer -I "$in" "vcan0=$(log_iface "$in")" &
pp=$!
track "$pp"
sleep 2
"$HIL_IP" link del "$V1" || fail "c: ip link del $V1 failed"
t_del=$EPOCHREALTIME
capture_stop "$p1" # candump ends with its interface anyway
# the witness of the new vcan1 listens on `any` before it exists (capture_of)
cap any "$c2.any" || fail "c: candump any did not start"
p2=$CAP_PID
sleep 1
daemon_alive || fail "c: the daemon died when $V1 went away"
vcan_up "$V1" || fail "c: re-creating $V1 failed"
t_up=$VCAN_T_UP
# input for 2.5 s more, however slow the VM was so far (the log is longer)
sleep 2.5
if kill -0 "$pp" 2>/dev/null; then
  kill "$pp"
  wait "$pp"
else
  wait "$pp" || fail "c: canplayer failed"
fi
sleep 0.3
stop_all c "$p0" "$p2"
capture_of "$c2.any" "$V1" "$c2"
rm -f "$c2.any"
meta c_t_del "$t_del"
meta c_t_up "$t_up"
first=$(foreign "$c2" "$in" | awk '{print substr($1, 2, length($1) - 2); exit}')
[ -n "$first" ] || fail "c: no daemon frames on $V1 after it was re-created"
resume_gap "$first"
gap=$GAP_MS
meta c_resume_ms "$gap"
meta c_resume_hi_ms "$GAP_HI_MS"
last_in=$(own "$c0" "$in" | awk '{t = substr($1, 2, length($1) - 2)} END {print t}')
after_s=$(ms_between "$VCAN_T_UP_DONE" "$last_in")
c_before=$(n_foreign "$c1" "$in")
c_after=$(n_foreign "$c2" "$in")
c_out0=$(n_foreign "$c0" "$in")
[ "$c_out0" = 0 ] || fail "c: $c_out0 daemon frames on vcan0"
ok=$(awk -v g="$gap" 'BEGIN{print (g <= 1000) ? 1 : 0}')
[ "$ok" = 1 ] || fail "c: frames on $V1 resumed $GAP_TEXT (limit 1000 ms)"
ok=$(awk -v a="$after_s" 'BEGIN{print (a >= 1000) ? 1 : 0}')
[ "$ok" = 1 ] || fail "c: the input ended $after_s ms after $V1 came back: too little to compare"
say "c: $V1 frames resumed $GAP_TEXT; $c_before daemon frames before, $c_after after; input went on $after_s ms after link up"

# ---- d: a cangw bridge vcan1 -> vcan0, declared in the config
"$EPB" check-config --config "$cfg_d" >"$HIL_OUT/check-d.txt" 2>&1 ||
  fail "d: check-config refuses the bridged config: $(tail -n1 "$HIL_OUT/check-d.txt")"
grep -q "^bus vcan0" "$HIL_OUT/check-d.txt" && grep -q "^bus vcan1" "$HIL_OUT/check-d.txt" ||
  fail "d: check-config does not print both buses"
# the loop guard: the same, but the channel's input is EPBE_Health (one of
# its outputs, sent on vcan1 and bridged to vcan0 where the input is read)
sed -e 's/^input_message = .*/input_message = "EPBE_Health"/' -e 's/^input_signal = .*/input_signal = "EPBE_InputAge"\ninput_unit = "kPa"/' \
  -e '/^input_counter_signal/d; /^max_counter_step/d; /^input_checksum/d' "$cfg_d" >"$HIL_OUT/two-buses-loop.toml"
sed '/^\[\[can.bridges\]\]/,$d' "$HIL_OUT/two-buses-loop.toml" >"$HIL_OUT/two-buses-loop-nobridge.toml"
"$EPB" check-config --config "$HIL_OUT/two-buses-loop.toml" >"$HIL_OUT/check-loop.txt" 2>&1
rc_loop=$?
"$EPB" check-config --config "$HIL_OUT/two-buses-loop-nobridge.toml" >"$HIL_OUT/check-loop-nobridge.txt" 2>&1
rc_nob=$?
[ "$rc_nob" = 0 ] || fail "d: check-config refuses the loop variant even without the bridge (status $rc_nob): $(tail -n1 "$HIL_OUT/check-loop-nobridge.txt")"
[ "$rc_loop" = 78 ] || fail "d: check-config took the loop variant with the bridge (status $rc_loop, want 78)"
grep -q "bridged to vcan0" "$HIL_OUT/check-loop.txt" || fail "d: the refusal does not name the bridge: $(tail -n1 "$HIL_OUT/check-loop.txt")"
say "d: check-config: bridged config accepted (buses vcan0, vcan1); input = an output's ID: accepted without the bridge, refused (78) with it"
abc="a: 0 daemon frames on vcan0, $a_out1 on $V1; b: $b_out0 on vcan0, $b_out1 on $V1; c: resumed $gap ms after \`ip link set up\` returned ($GAP_HI_MS ms after it began)"
# Without a working cangw the bridge run cannot be made: the case is then
# SKIP (a, b and c passed), never PASS.
command -v cangw >/dev/null || skip "$abc; d: no cangw in this system: the bridge run was not made"
cangw -A -s "$V1" -d vcan0 -e >"$HIL_OUT/cangw.txt" 2>&1 ||
  skip "$abc; d: cangw -A failed ($(cat "$HIL_OUT/cangw.txt"); can-gw module loaded? $(grep -c can_gw /proc/modules)): the bridge run was not made"
cangw -L >>"$HIL_OUT/cangw.txt" 2>&1
in=$HIL_INPUT/two-buses.log
c0=$HIL_OUT/d-vcan0.log
c1=$HIL_OUT/d-vcan1.log
cap vcan0 "$c0" || fail "d: candump vcan0 did not start"
p0=$CAP_PID
cap "$V1" "$c1" || fail "d: candump $V1 did not start"
p1=$CAP_PID
start "$cfg_d" --record "$HIL_OUT/d-record.log"
wait_foreign "$c1" 10 "$in" || fail "d: the daemon sent nothing on $V1 within 10 s"
play "$in" || fail "d: canplayer failed"
sleep 0.3
stop_all d "$p0" "$p1"
cangw -F
d_in=$(n_own "$c0" "$in")
d_out0=$(n_foreign "$c0" "$in")
d_out1=$(n_foreign "$c1" "$in")
[ "$d_in" = "$(frames "$in")" ] || fail "d: candump caught $d_in of the $(frames "$in") input frames on vcan0"
[ "$d_out1" -gt 0 ] || fail "d: no daemon frames on $V1"
[ "$d_out0" -gt 0 ] || fail "d: cangw copied none of the daemon's frames to vcan0"
d=$((d_out0 - d_out1))
[ "${d#-}" -le 2 ] || fail "d: cangw copied $d_out0 of the daemon's $d_out1 frames to vcan0"
say "d: $d_out1 daemon frames on $V1, $d_out0 copied to vcan0 by cangw"
meta d_out0 "$d_out0"
meta d_out1 "$d_out1"
pass "$abc; d: cangw copied $d_out0 of $d_out1 to vcan0"

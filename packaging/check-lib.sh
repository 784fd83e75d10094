# The steps of packaging/check.sh on this machine (sourced by it): lint,
# install, the daemon started as the unit says, missions, access, upgrade,
# remove and purge. The container's steps are in check-container.sh.
# shellcheck shell=bash

source "$(dirname "${BASH_SOURCE[0]}")/check-container.sh"

MISSION=/etc/mavlaunch/missions/lab-mockup.toml
CARRIER=/etc/mavlaunch/carrier.toml
STATE=/var/lib/mavlaunch
made_users=()
daemon_pid=""
notify_pid=""

say() { printf '   %s\n' "$*"; }
step() {
  printf '== deb %s (at %ss)\n' "$*" "$SECONDS"
}
fail() {
  echo "packaging/check.sh: FAIL: $*" >&2
  exit 1
}

cleanup() {
  local rc=$?
  set +e
  [ -n "$daemon_pid" ] && kill -KILL "$daemon_pid" 2>/dev/null && wait "$daemon_pid" 2>/dev/null
  [ -n "$notify_pid" ] && kill "$notify_pid" 2>/dev/null && wait "$notify_pid" 2>/dev/null
  container_cleanup
  if dpkg-query -W -f '${Status}' mavlaunch 2>/dev/null | grep -Eq 'installed|config-files|half'; then
    dpkg --purge mavlaunch >/dev/null 2>&1
  fi
  for u in "${made_users[@]}"; do userdel "$u" 2>/dev/null; done
  if [ "$had_user" = 0 ]; then
    userdel mavlaunch 2>/dev/null
    groupdel mavlaunch 2>/dev/null
  fi
  # Refused at the start if they existed: these are the check's own.
  rm -rf /etc/mavlaunch /var/lib/mavlaunch /run/mavlaunch "$work"
  if [ "$rc" != 0 ]; then echo "packaging/check.sh: failed (exit $rc)" >&2; fi
  return "$rc"
}

# The value of KEY in a JSON object (strings bare, others as JSON).
jget() {
  python3 -c 'import json, sys
v = json.loads(sys.argv[1]).get(sys.argv[2])
print(v if isinstance(v, str) else json.dumps(v))' "$1" "$2"
}

# 1. lintian: no error; every warning's tag explained in lintian-tags.txt.
lintian_check() {
  local deb="$1" report tags unexplained=() rc=0
  # Exit 1: errors (--fail-on error); anything else but 0: lintian failed.
  report="$(lintian --fail-on error --info --display-info --pedantic --tag-display-limit 0 "$deb" 2>&1)" || rc=$?
  grep -E '^[EWIPXO]: ' <<<"$report" | sed 's/^/   lintian: /' || true
  case "$rc" in 0 | 1) ;; *) echo "$report"; fail "lintian did not run (exit $rc)" ;; esac
  if [ "$rc" = 1 ] || grep -Eq '^E: ' <<<"$report"; then fail "lintian reports errors"; fi
  tags="$({ grep -E '^W: ' <<<"$report" || true; } | awk '{print $3}' | sort -u)"
  for t in $tags; do
    grep -q "^$t: ." "$here/lintian-tags.txt" || unexplained+=("$t")
  done
  [ ${#unexplained[@]} -eq 0 ] || fail "lintian warnings not explained in packaging/lintian-tags.txt: ${unexplained[*]}"
  say "lintian: no errors; $(wc -w <<<"$tags") warning tag(s), each explained in packaging/lintian-tags.txt"
}

# Nothing but dpkg's own lines: the maintainer scripts said nothing.
only_dpkg_lines() {
  local log="$1" what="$2" extra
  extra="$(grep -Ev '^(Selecting previously unselected package|\(Reading database|Preparing to unpack|Unpacking|Setting up|Processing triggers for|Removing|Purging configuration files for)' "$log" || true)"
  [ -z "$extra" ] || { cat "$log"; fail "$what: the maintainer scripts are not quiet: $extra"; }
}

# 2. What the package put where, the user, the state directory, --version.
installed_files_check() {
  local version="$1" f sub conffiles missing=()
  for f in /usr/bin/mavlaunch /usr/lib/systemd/system/mavlaunch.service \
    /usr/lib/sysusers.d/mavlaunch.conf /usr/lib/tmpfiles.d/mavlaunch.conf "$CARRIER" "$MISSION" \
    /etc/mavlaunch/missions/open-field.yaml /etc/mavlaunch/missions/scenes/lab-mockup.toml \
    /usr/share/doc/mavlaunch/README.md /usr/share/doc/mavlaunch/copyright \
    /usr/share/doc/mavlaunch/changelog.Debian.gz /usr/share/doc/mavlaunch/README.Debian \
    /usr/share/doc/mavlaunch/foxglove-layout.json /usr/share/man/man1/mavlaunch.1.gz \
    /usr/share/bash-completion/completions/mavlaunch /usr/share/zsh/vendor-completions/_mavlaunch \
    /usr/share/fish/vendor_completions.d/mavlaunch.fish; do
    [ -f "$f" ] || missing+=("$f")
  done
  # A page for every subcommand `mavlaunch --help` lists.
  for sub in $(mavlaunch --help | sed -n '/^Commands:/,/^$/p' | awk 'NR > 1 && NF {print $1}'); do
    [ "$sub" = help ] || [ -f "/usr/share/man/man1/mavlaunch-$sub.1.gz" ] || missing+=("mavlaunch-$sub.1.gz")
  done
  [ ${#missing[@]} -eq 0 ] || fail "not installed: ${missing[*]}"
  conffiles="$(dpkg-query -W -f '${Conffiles}' mavlaunch)"
  for f in "$CARRIER" "$MISSION"; do
    grep -q " $f " <<<"$conffiles" || fail "$f is not a conffile"
  done
  getent passwd mavlaunch >/dev/null || fail "no user mavlaunch"
  getent group mavlaunch >/dev/null || fail "no group mavlaunch"
  [ "$(stat -c '%U:%G %a' "$STATE")" = "mavlaunch:mavlaunch 750" ] || fail "$STATE: $(stat -c '%U:%G %a' "$STATE")"
  # The package ships no md5sums; dpkg records them at unpacking, so
  # --verify has something to check.
  [ -s /var/lib/dpkg/info/mavlaunch.md5sums ] || fail "dpkg recorded no md5sums for mavlaunch"
  dpkg --verify mavlaunch || fail "dpkg --verify mavlaunch"
  local line commit
  line="$(mavlaunch --version)"
  commit="$(git -C "$root" rev-parse --short=12 HEAD 2>/dev/null || echo unknown)"
  [ "$line" = "mavlaunch ${version%-*} (commit $commit)" ] || fail "--version: '$line', expected version ${version%-*} and commit $commit"
  say "installed $(dpkg-query -W -f '${Version}' mavlaunch): $(dpkg -L mavlaunch | grep -c '^/usr/share/man/man1/mavlaunch') man pages, $(wc -l <<<"$conffiles") conffiles, user and group mavlaunch, $STATE 0750; '$line'"
}

# 4. man renders; bash completes `mavlaunch ab` to `abort`.
man_and_completion_check() {
  local page reply
  page="$(MANWIDTH=80 man mavlaunch 2>&1)" || fail "man mavlaunch: $page"
  grep -q 'SYNOPSIS' <<<"$page" && grep -q 'mavlaunch-daemon(1)' <<<"$page" || fail "man mavlaunch renders no synopsis or no subcommand list"
  page="$(MANWIDTH=80 man mavlaunch-abort 2>&1)" || fail "man mavlaunch-abort: $page"
  grep -q -- '--reason' <<<"$page" || fail "man mavlaunch-abort lacks --reason"
  # bash-completion loads a command's completion on first use, by name.
  reply="$(bash -c '
    source /usr/share/bash-completion/bash_completion
    __load_completion mavlaunch || exit 3
    fn=$(complete -p mavlaunch | sed -E "s/.* -F ([^ ]+) .*/\1/")
    COMP_WORDS=(mavlaunch ab); COMP_CWORD=1; COMP_LINE="mavlaunch ab"; COMP_POINT=${#COMP_LINE}
    "$fn" mavlaunch ab mavlaunch
    echo "${COMPREPLY[*]}"')" || fail "bash completion did not load"
  [ "$reply" = abort ] || fail "bash completes 'mavlaunch ab' to '$reply'"
  say "man mavlaunch and man mavlaunch-abort render; bash completes 'mavlaunch ab' to '$reply'"
  for sh in zsh fish; do
    if command -v "$sh" >/dev/null 2>&1; then
      case "$sh" in
        zsh) zsh -n /usr/share/zsh/vendor-completions/_mavlaunch || fail "zsh -n _mavlaunch" ;;
        fish) fish -n /usr/share/fish/vendor_completions.d/mavlaunch.fish || fail "fish -n mavlaunch.fish" ;;
      esac
      say "$sh parses its completion"
    else
      say "$sh completion installed; skipped parsing it: $sh is not installed"
    fi
  done
}

# The [Service] settings the daemon is started with, from the installed
# unit (one value each but Environment=; nothing this check cannot
# reproduce: no specifiers, no quoting, no ExecStart prefixes).
unit_settings() {
  local unit="$1" v
  get() { sed -n "s/^$1=//p" "$unit"; }
  v="$(get ExecStart)"
  [ "$(wc -l <<<"$v")" = 1 ] || fail "ExecStart: one line expected"
  case "$v" in [-@+!:]* | *%* | *\"* | *\'*) fail "ExecStart uses what this check cannot reproduce: $v" ;; esac
  read -ra exec_start <<<"$v"
  unit_user="$(get User)"
  unit_group="$(get Group)"
  unit_supp="$(get SupplementaryGroups | paste -sd' ')"
  unit_env=()
  while read -r v; do
    [ -z "$v" ] || { case "$v" in *\"* | *\'* | *%*) fail "Environment= quoting: $v" ;; esac; read -ra e <<<"$v"; unit_env+=("${e[@]}"); }
  done <<<"$(get Environment)"
  unit_umask="$(get UMask)"
  unit_nofile="$(get LimitNOFILE)"
  [[ "$unit_nofile" =~ ^[0-9]+$ ]] || fail "LimitNOFILE=$unit_nofile: one number (soft and hard alike) is read here"
  runtime_dir="/run/$(get RuntimeDirectory)"
  runtime_mode="$(get RuntimeDirectoryMode)"
  state_dir="/var/lib/$(get StateDirectory)"
  config_dir="/etc/$(get ConfigurationDirectory)"
  v="$(get WatchdogSec)"
  [[ "$v" =~ ^([0-9]+)s?$ ]] || fail "WatchdogSec=$v: only seconds are read here"
  watchdog_usec=$((BASH_REMATCH[1] * 1000000))
  [ "$state_dir" = "$STATE" ] || fail "StateDirectory= is not $STATE"
  say "ExecStart=${exec_start[*]}"
  say "User=$unit_user Group=$unit_group SupplementaryGroups=$unit_supp UMask=$unit_umask Environment=${unit_env[*]} WatchdogSec=$((watchdog_usec / 1000000))s LimitNOFILE=$unit_nofile"
}

# The daemon's open-file limit is the unit's LimitNOFILE=, and the abort
# socket's connection cap it derived from it (its log says both) stays
# below it. $1: the daemon's pid; the rest: how to reach it.
open_files_check() {
  local pid="$1" limits cap
  shift
  limits="$("$@" cat "/proc/$pid/limits")"
  grep -Eq "^Max open files\s+$unit_nofile\s+$unit_nofile\s" <<<"$limits" \
    || fail "the daemon's open-file limit is not LimitNOFILE=$unit_nofile: $(grep '^Max open files' <<<"$limits")"
  cap="$(sed -n "s/.*open-file limit $unit_nofile: the abort socket serves \([0-9]*\) connections at once.*/\1/p" | tail -1)"
  [ -n "$cap" ] || fail "the daemon's log does not say the abort socket's cap at the open-file limit $unit_nofile"
  [ "$cap" -lt "$unit_nofile" ] || fail "the abort socket's cap $cap is not below LimitNOFILE=$unit_nofile"
  say "open files: limit $unit_nofile (LimitNOFILE=), the abort socket serves $cap connections at once"
}

# A notify socket of ours: each datagram's lines, with the time.
start_notify_listener() {
  notify_sock="$work/notify.sock"
  notify_log="$work/notify.log"
  rm -f "$notify_sock"
  : >"$notify_log"
  # Times in seconds since the listener started, just before the daemon.
  python3 -u -c 'import os, socket, sys, time
t0 = time.monotonic()
s = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
s.bind(sys.argv[1]); os.chmod(sys.argv[1], 0o666)
with open(sys.argv[2], "a", buffering=1) as log:
    while True:
        for line in s.recv(65536).decode("utf-8", "replace").splitlines():
            log.write("%.3f %s\n" % (time.monotonic() - t0, line))' "$notify_sock" "$notify_log" &
  notify_pid=$!
  for _ in $(seq 50); do [ -S "$notify_sock" ] && return; sleep 0.1; done
  fail "the notify listener did not start"
}

# 5. The daemon as systemd would start it: the unit's directories made as
# systemd makes them, the environment systemd gives a service with User=,
# then setpriv to the unit's user, group and supplementary groups with no
# capabilities and no new privileges, and ExecStart as it is written.
start_as_unit() {
  local home shell groups g pid_status uid gid
  install -d -m "$runtime_mode" -o "$unit_user" -g "$unit_group" "$runtime_dir"
  home="$(getent passwd "$unit_user" | cut -d: -f6)"
  shell="$(getent passwd "$unit_user" | cut -d: -f7)"
  groups="$(id -Gn "$unit_user" | tr ' ' '\n' | { grep -vx "$unit_group" || true; } | tr '\n' ' ')$unit_supp"
  groups="$(tr ' ' '\n' <<<"$groups" | awk 'NF && !seen[$0]++' | paste -sd, -)"
  start_notify_listener
  (
    umask "$unit_umask"
    ulimit -n "$unit_nofile"
    cd /
    exec env -i PATH=/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin \
      HOME="$home" USER="$unit_user" LOGNAME="$unit_user" SHELL="$shell" \
      INVOCATION_ID="$(od -An -N16 -tx1 /dev/urandom | tr -d ' \n')" \
      NOTIFY_SOCKET="$notify_sock" WATCHDOG_USEC="$watchdog_usec" WATCHDOG_PID="$BASHPID" \
      SYSTEMD_EXEC_PID="$BASHPID" RUNTIME_DIRECTORY="$runtime_dir" STATE_DIRECTORY="$state_dir" \
      CONFIGURATION_DIRECTORY="$config_dir" "${unit_env[@]}" \
      setpriv --reuid="$unit_user" --regid="$unit_group" --groups="$groups" \
      --inh-caps=-all --bounding-set=-all --no-new-privs -- "${exec_start[@]}"
  ) >>"$work/daemon.log" 2>&1 &
  daemon_pid=$!
  for _ in $(seq 300); do
    grep -q ' READY=1$' "$notify_log" && break
    kill -0 "$daemon_pid" 2>/dev/null || { cat "$work/daemon.log"; fail "the daemon exited before READY=1"; }
    sleep 0.1
  done
  grep -q ' READY=1$' "$notify_log" || { cat "$work/daemon.log"; fail "no READY=1 within 30 s"; }
  pid_status="$(cat "/proc/$daemon_pid/status")"
  uid="$(id -u "$unit_user")"
  gid="$(getent group "$unit_group" | cut -d: -f3)"
  grep -Eq "^Uid:\s+$uid\s+$uid\s+$uid\s+$uid$" <<<"$pid_status" || fail "the daemon is not uid $uid"
  grep -Eq "^Gid:\s+$gid\s+$gid\s+$gid\s+$gid$" <<<"$pid_status" || fail "the daemon is not gid $gid"
  for g in $unit_supp; do
    grep -Eq "^Groups:.*\b$(getent group "$g" | cut -d: -f3)\b" <<<"$pid_status" || fail "the daemon is not in group $g"
  done
  grep -q '^NoNewPrivs:\s*1' <<<"$pid_status" || fail "NoNewPrivs is not set"
  grep -q '^CapEff:\s*0000000000000000' <<<"$pid_status" || fail "the daemon has capabilities"
  sockets_check
  open_files_check "$daemon_pid" <"$work/daemon.log"
  say "READY=1 $(awk '/ READY=1$/ {print $1; exit}' "$notify_log")s after the start; pid $daemon_pid uid $unit_user gid $unit_group groups $groups, no capabilities, no new privileges; status: $(sed -n 's/^[0-9.]* STATUS=//p' "$notify_log" | tail -1)"
}

# The sockets and their directory belong to the unit's group.
sockets_check() {
  local runner=("$@") s
  [ "$("${runner[@]}" stat -c '%U:%G %a' "$runtime_dir")" = "$unit_user:$unit_group ${runtime_mode#0}" ] \
    || fail "$runtime_dir: $("${runner[@]}" stat -c '%U:%G %a' "$runtime_dir")"
  for s in control.sock abort.sock; do
    [ "$("${runner[@]}" stat -c '%U:%G %a %F' "$runtime_dir/$s")" = "$unit_user:$unit_group 660 socket" ] \
      || fail "$runtime_dir/$s: $("${runner[@]}" stat -c '%U:%G %a %F' "$runtime_dir/$s")"
  done
}

# Every WATCHDOG=1 gap so far shorter than the watchdog's interval.
watchdog_kept_beating() {
  local pings widest
  pings="$(grep -c ' WATCHDOG=1$' "$notify_log" || true)"
  [ "$pings" -ge 2 ] || fail "$pings WATCHDOG=1 pings"
  widest="$(awk '/ WATCHDOG=1$/ { if (last) { g = $1 - last; if (g > w) w = g } last = $1 } END { printf "%.1f", w }' "$notify_log")"
  awk -v w="$widest" -v lim="$((watchdog_usec / 1000000))" 'BEGIN { exit !(w < lim) }' \
    || fail "a ${widest}s gap between WATCHDOG=1 pings (the watchdog allows ${watchdog_usec}us)"
  say "$pings WATCHDOG=1 pings, the widest gap ${widest}s (the unit allows $((watchdog_usec / 1000000))s)"
}

# 6. The lab mission through the daemon, as the operator in "$@": started,
# its release gate confirmed, done; the daemon's hold (the MAV landed away
# from its dock) released.
run_mission() {
  local as=("$@") s phase out t0=$SECONDS confirmed=0 run_dir outcome
  out="$("${as[@]}" mavlaunch start "$MISSION" 2>&1)" || fail "mavlaunch start: $out"
  while :; do
    s="$("${as[@]}" mavlaunch status --json)" || fail "mavlaunch status"
    phase="$(jget "$s" phase)"
    [ "$phase" = running ] || break
    if [ "$confirmed" = 0 ] && [[ "$(jget "$s" holding)" == *"confirm the release"* ]]; then
      "${as[@]}" mavlaunch confirm >/dev/null || fail "mavlaunch confirm"
      confirmed=1
    fi
    [ $((SECONDS - t0)) -lt 300 ] || fail "the mission did not end within 300 s: $s"
    sleep 1
  done
  [ "$(jget "$s" state_path)" = Done ] || fail "the mission ended in $(jget "$s" state_path): $s"
  [ "$confirmed" = 1 ] || fail "the mission never waited at its release gate"
  run_dir="$(jget "$s" run_dir)"
  # Read as the operator: the group reads the runs (0750/0640).
  outcome="$("${as[@]}" cat "$run_dir/summary.json" | python3 -c 'import json, sys; print(json.load(sys.stdin)["outcome"])')"
  [ "$outcome" = completed ] || fail "$run_dir/summary.json: outcome $outcome"
  if [ "$phase" = holding ]; then
    "${as[@]}" mavlaunch confirm --hold >/dev/null || fail "mavlaunch confirm --hold"
  fi
  s="$("${as[@]}" mavlaunch status --json)"
  [ "$(jget "$s" phase)" = idle ] || fail "not idle after the mission: $s"
  say "lab-mockup completed in $((SECONDS - t0))s (release confirmed by the operator), run $run_dir, daemon idle again"
}

# 7. The operator (in "$@") reads status and aborts a running mission; a
# user outside the group can do neither.
access_check() {
  local as=("$@") out s t0=$SECONDS reason="packaging check: operator abort" op_uid
  if out="$(runuser -u mlcheck-out -- mavlaunch status 2>&1)"; then fail "a user outside the group read status: $out"; fi
  grep -q 'permission denied' <<<"$out" || fail "outside the group, status failed otherwise: $out"
  s="$("${as[@]}" mavlaunch status --json)" || fail "the operator cannot read status"
  [ "$(jget "$s" ok)" = true ] || fail "status: $s"
  "${as[@]}" mavlaunch start "$MISSION" >/dev/null || fail "mavlaunch start"
  while s="$("${as[@]}" mavlaunch status --json)" && [ "$(jget "$s" state)" != reconstruct ]; do
    [ $((SECONDS - t0)) -lt 120 ] || fail "the mission never reached Reconstruct: $s"
    sleep 0.5
  done
  if out="$(runuser -u mlcheck-out -- mavlaunch abort --reason outsider 2>&1)"; then fail "a user outside the group aborted: $out"; fi
  grep -q 'permission denied' <<<"$out" || fail "outside the group, abort failed otherwise: $out"
  [ "$(jget "$("${as[@]}" mavlaunch status --json)" phase)" = running ] || fail "the mission stopped after the outsider's abort"
  "${as[@]}" mavlaunch abort --reason "$reason" >/dev/null || fail "the operator's abort"
  while s="$("${as[@]}" mavlaunch status --json)" && [ "$(jget "$s" phase)" = running ]; do
    [ $((SECONDS - t0)) -lt 180 ] || fail "the abort did not end the mission: $s"
    sleep 0.5
  done
  [ "$(jget "$s" state_path)" = Aborted ] || fail "after the abort: $s"
  [[ "$(jget "$s" last_fault)" == *"$reason"* ]] || fail "the abort's reason is not the last fault: $s"
  op_uid="$(id -u mlcheck-op)"
  "${as[@]}" mavlaunch journal show latest --json --state-dir "$STATE" 2>/dev/null \
    | grep '"kind":"operator"' | grep -F "abort: $reason" | grep -q "uid $op_uid" \
    || fail "the journal has no abort by uid $op_uid"
  if [ "$(jget "$s" phase)" = holding ]; then
    "${as[@]}" mavlaunch confirm --hold >/dev/null || fail "confirm --hold after the abort"
  fi
  say "outside the group: status and abort refused (permission denied), the mission unaffected"
  say "the operator (uid $op_uid, group mavlaunch by usermod -aG): status, then abort in Reconstruct: Aborted, journaled with its uid"
}

stop_setpriv_daemon() {
  local rc=0
  kill -TERM "$daemon_pid"
  for _ in $(seq 600); do kill -0 "$daemon_pid" 2>/dev/null || break; sleep 0.1; done
  kill -0 "$daemon_pid" 2>/dev/null && fail "the daemon did not stop within 60 s of SIGTERM"
  wait "$daemon_pid" || rc=$?
  daemon_pid=""
  [ "$rc" = 0 ] || { tail -20 "$work/daemon.log"; fail "the daemon exited $rc after SIGTERM"; }
  grep -q ' STOPPING=1$' "$notify_log" || fail "no STOPPING=1"
  [ ! -e "$runtime_dir/control.sock" ] || fail "the control socket is left behind"
  kill "$notify_pid" 2>/dev/null
  wait "$notify_pid" 2>/dev/null || true
  notify_pid=""
  rm -rf "$runtime_dir"
  say "SIGTERM: STOPPING=1, exit 0, sockets removed"
}

# 8. On this machine (no systemd running): the upgrade is quiet, keeps the
# state and the site's edited carrier, and the new daemon reads both.
upgrade_check() {
  local deb2="$1" version2="$2" sum runs
  echo "# edited by the site (packaging check)" >>"$CARRIER"
  sum="$(sha256sum "$CARRIER")"
  runs="$(ls "$STATE/runs")"
  dpkg -i "$deb2" </dev/null >"$work/upgrade.log" 2>&1 || { cat "$work/upgrade.log"; fail "dpkg -i (upgrade)"; }
  only_dpkg_lines "$work/upgrade.log" "the upgrade with no systemd running"
  [ "$(dpkg-query -W -f '${Version}' mavlaunch)" = "$version2" ] || fail "not upgraded"
  [ "$(sha256sum "$CARRIER")" = "$sum" ] || fail "the upgrade changed the edited carrier"
  if ls /etc/mavlaunch/*.dpkg-* /etc/mavlaunch/missions/*.dpkg-* 2>/dev/null; then fail "dpkg left new conffile versions beside the site's"; fi
  [ "$(ls "$STATE/runs")" = "$runs" ] || fail "the upgrade changed $STATE/runs"
  runuser -u mlcheck-op -- mavlaunch journal show latest --state-dir "$STATE" >/dev/null 2>&1 || fail "the old run's journal does not read"
  start_as_unit
  [ "$(jget "$(runuser -u mlcheck-op -- mavlaunch status --json)" phase)" = idle ] || fail "the upgraded daemon is not idle"
  stop_setpriv_daemon
  say "upgraded to $version2 quietly; $CARRIER kept as edited (no .dpkg-dist); $(wc -l <<<"$runs") runs kept, their journals read; the upgraded daemon started idle on them"
}

leftovers() {
  find /etc /usr /var/lib /run -name '*mavlaunch*' -not -path '/var/lib/dpkg/*' 2>/dev/null | sort
}

# 9. remove, purge (the state kept), reinstall, purge with the site's
# request to remove the state.
remove_purge_check() {
  local deb2="$1" left
  dpkg -r mavlaunch </dev/null >"$work/remove.log" 2>&1 || { cat "$work/remove.log"; fail "dpkg -r"; }
  only_dpkg_lines "$work/remove.log" "remove with no systemd running"
  [ ! -e /usr/bin/mavlaunch ] || fail "remove left /usr/bin/mavlaunch"
  [ -f "$CARRIER" ] && [ -d "$STATE/runs" ] || fail "remove did not keep the configuration and the state"
  say "removed: /usr/bin/mavlaunch gone; $CARRIER and $STATE kept; left on disk:"
  leftovers | sed 's/^/     /'
  dpkg -P mavlaunch </dev/null >"$work/purge.log" 2>&1 || { cat "$work/purge.log"; fail "dpkg -P"; }
  grep -q "kept the runs and journals in $STATE" "$work/purge.log" || { cat "$work/purge.log"; fail "purge did not say it kept the state"; }
  [ ! -e /etc/mavlaunch ] || fail "purge left /etc/mavlaunch"
  [ -d "$STATE/runs" ] || fail "purge removed the state unasked"
  left="$(leftovers)"
  [ "$left" = "$STATE" ] || fail "purge left: $left"
  say "purged: /etc/mavlaunch gone; the state kept (no $config_dir/purge-removes-state); left on disk: $left; user and group: $(getent passwd mavlaunch | cut -d: -f1,3,6)"
  dpkg -i "$deb2" </dev/null >"$work/reinstall.log" 2>&1 || { cat "$work/reinstall.log"; fail "dpkg -i (again)"; }
  touch /etc/mavlaunch/purge-removes-state
  dpkg -P mavlaunch </dev/null >"$work/purge2.log" 2>&1 || { cat "$work/purge2.log"; fail "dpkg -P (again)"; }
  left="$(leftovers)"
  [ -z "$left" ] || fail "purge with purge-removes-state left: $left"
  say "reinstalled, then purged with /etc/mavlaunch/purge-removes-state: nothing left under /etc, /usr, /var/lib, /run; the user and group stay, as system users do (the check removes them)"
}

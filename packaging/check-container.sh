# The unit under systemd itself, for packaging/check.sh (sourced through
# check-lib.sh): this machine's root, with the package installed, seen
# through an overlay (writes go to a tmpfs and are thrown away) and booted
# with systemd-nspawn, systemd as PID 1, on a private network (loopback
# only: the simulated carrier's Tello is on 127.0.0.1). Commands run in it
# through nsenter. Where any of that cannot be done, `container_boot` says
# why and the check goes on without it.
# shellcheck shell=bash

ct_root=""
ct_mounted=0
nspawn_pid=""
leader=""
container_why=""

ct() { nsenter -t "$leader" -m -u -i -n -p -- "$@"; }

# A unit property as systemd has it.
prop() { ct systemctl show -P "$1" mavlaunch.service; }

container_boot() {
  local state
  ct_root="$work/ct"
  if ! command -v systemd-nspawn >/dev/null 2>&1; then
    container_why="systemd-nspawn is not installed (package systemd-container)"
  elif ! mkdir -p "$ct_root" || ! mount -t tmpfs -o mode=0755 mlcheck "$ct_root"; then
    container_why="cannot mount a tmpfs"
  else
    ct_mounted=1
    mkdir -p "$ct_root/upper" "$ct_root/work" "$ct_root/merged"
    if ! mount -t overlay overlay -o "lowerdir=/,upperdir=$ct_root/upper,workdir=$ct_root/work" "$ct_root/merged" 2>"$work/overlay.log"; then
      container_why="cannot mount an overlay of / ($(cat "$work/overlay.log"))"
    else
      ct_mounted=2
      # A booted robot has no policy-rc.d; an image-building container's
      # forbids every service action (exit 101), which deb-systemd-invoke
      # obeys. Removed from the overlay only.
      if [ -e "$ct_root/merged/usr/sbin/policy-rc.d" ]; then
        rm -f "$ct_root/merged/usr/sbin/policy-rc.d"
        say "removed the image's /usr/sbin/policy-rc.d from the container's overlay"
      fi
      # In the container's root (its /run is a tmpfs of its own).
      mkdir -p "$ct_root/merged/mlcheck"
      cp "$deb2" "$ct_root/merged/mlcheck/"
      systemd-nspawn --quiet --register=no --keep-unit --link-journal=no --console=passive \
        --private-network -D "$ct_root/merged" -M "mlcheck$$" \
        --boot -- systemd.unit=basic.target >"$work/nspawn.log" 2>&1 &
      nspawn_pid=$!
      for _ in $(seq 300); do
        kill -0 "$nspawn_pid" 2>/dev/null || break
        for c in $(pgrep -P "$nspawn_pid" || true); do
          [ "$(cat "/proc/$c/comm" 2>/dev/null)" = systemd ] && leader="$c"
        done
        [ -n "$leader" ] && break
        sleep 0.1
      done
      if [ -z "$leader" ]; then
        container_why="systemd-nspawn did not start systemd: $(tail -3 "$work/nspawn.log" | tr '\n' ' ')"
      else
        # systemctl talks to PID 1 on its private socket, there once
        # systemd has set itself up.
        for _ in $(seq 600); do
          nsenter -t "$leader" -m -- test -S /run/systemd/private 2>/dev/null && break
          sleep 0.1
        done
        state="$(timeout 120 nsenter -t "$leader" -m -u -i -n -p -- systemctl is-system-running --wait 2>&1 || true)"
        case "$state" in
          running | degraded) ;;
          *) container_why="systemd in the container did not finish booting ($state)" ;;
        esac
      fi
    fi
  fi
  if [ -n "$container_why" ]; then
    say "skipped: $container_why"
    container_cleanup
    return 1
  fi
  say "systemd $(ct systemctl --version | awk 'NR == 1 {print $2}') is PID 1 in a container (systemd-nspawn, overlay of /, private network): $state"
}

container_checks() {
  local main t0 ts1 ts2 main2 sum runs out
  ct systemctl daemon-reload
  # Type=notify: `start` returns once the daemon has sent READY=1.
  t0=$SECONDS
  if ! ct timeout 90 systemctl start mavlaunch.service; then
    ct journalctl -u mavlaunch --no-pager -n 40 || true
    fail "systemctl start mavlaunch in the container"
  fi
  [ "$(prop ActiveState)/$(prop SubState)" = active/running ] || fail "after start: $(prop ActiveState)/$(prop SubState)"
  [ "$(prop Type)" = notify ] || fail "Type=$(prop Type)"
  main="$(prop MainPID)"
  say "systemctl start returned after $((SECONDS - t0))s (Type=notify: READY=1 received); active/running, pid $main, status '$(prop StatusText)'"
  ct grep -q '^NoNewPrivs:\s*1' "/proc/$main/status" || fail "NoNewPrivs not set under systemd"
  ct grep -q '^Seccomp:\s*2' "/proc/$main/status" || fail "no system-call filter under systemd"
  ct grep -q '^CapEff:\s*0000000000000000' "/proc/$main/status" || fail "capabilities under systemd"
  [ "$(ct stat -c %U "/proc/$main")" = "$unit_user" ] || fail "the daemon is not $unit_user under systemd"
  sockets_check ct
  [ "$(prop LimitNOFILE)" = "$unit_nofile" ] || fail "LimitNOFILE=$(prop LimitNOFILE) under systemd"
  ct journalctl -u mavlaunch --no-pager -o cat | open_files_check "$main" ct
  say "hardening in force: no new privileges, a seccomp filter, no capabilities; sockets $unit_user:$unit_group 0660 in $runtime_dir 0750"
  # The watchdog: systemd stamps each WATCHDOG=1 it receives.
  [ "$(prop WatchdogUSec)" = "$((watchdog_usec / 1000000))s" ] || fail "WatchdogUSec=$(prop WatchdogUSec)"
  ts1="$(prop WatchdogTimestampMonotonic)"
  sleep 5
  ts2="$(prop WatchdogTimestampMonotonic)"
  [ "$ts1" -gt 0 ] && [ "$ts2" -gt "$ts1" ] || fail "no WATCHDOG=1 reached systemd ($ts1, then $ts2)"
  say "systemd received WATCHDOG=1: its watchdog stamp moved $(((ts2 - ts1) / 1000)) ms in 5 s"

  step "6. a mission through the unit under systemd"
  run_mission ct runuser -u mlcheck-op --
  if out="$(ct runuser -u mlcheck-out -- mavlaunch status 2>&1)"; then fail "outside the group, status under systemd: $out"; fi
  grep -q 'permission denied' <<<"$out" || fail "outside the group, under systemd: $out"
  say "outside the group: refused (permission denied)"

  step "5. the watchdog: a frozen daemon is killed and restarted"
  t0=$SECONDS
  ct kill -STOP "$main"
  for _ in $(seq 300); do
    [ "$(prop ActiveState)" != active ] && break
    sleep 0.1
  done
  ct journalctl -u mavlaunch --no-pager -o cat | grep -q 'Watchdog timeout' \
    || fail "systemd did not time the frozen daemon out"
  # SIGABRT waits while the process is stopped; let it land.
  ct kill -CONT "$main" 2>/dev/null || true
  for _ in $(seq 600); do
    [ "$(prop NRestarts)" -ge 1 ] && [ "$(prop ActiveState)" = active ] && break
    sleep 0.1
  done
  main2="$(prop MainPID)"
  [ "$(prop NRestarts)" -ge 1 ] && [ "$(prop ActiveState)" = active ] && [ "$main2" != "$main" ] \
    || fail "not restarted after the watchdog: $(prop ActiveState), NRestarts=$(prop NRestarts)"
  say "frozen (SIGSTOP): 'Watchdog timeout' after $((SECONDS - t0))s... killed, restarted (NRestarts=$(prop NRestarts), pid $main2), active again"

  step "8. upgrade under systemd with the service running"
  echo "# edited by the site (packaging check, in the container)" | ct tee -a "$CARRIER" >/dev/null
  sum="$(ct sha256sum "$CARRIER")"
  runs="$(ct ls "$STATE/runs")"
  out="$(ct dpkg -i "/mlcheck/$(basename "$deb2")" </dev/null 2>&1)" || { echo "$out"; fail "dpkg -i in the container"; }
  grep -q 'the service still runs the previous version' <<<"$out" || { echo "$out"; fail "the upgrade did not say the service keeps running"; }
  [ "$(prop MainPID)" = "$main2" ] && [ "$(prop ActiveState)" = active ] || fail "the upgrade restarted or stopped the service"
  [ "$(ct sha256sum "$CARRIER")" = "$sum" ] || fail "the upgrade changed the edited carrier"
  [ "$(ct ls "$STATE/runs")" = "$runs" ] || fail "the upgrade changed the state"
  ct systemctl restart mavlaunch.service || fail "systemctl restart after the upgrade"
  [ "$(jget "$(ct runuser -u mlcheck-op -- mavlaunch status --json)" phase)" = idle ] || fail "not idle after the restart"
  say "upgraded while running: the service kept its pid ($main2) and said to restart when idle; carrier and runs kept; restarted by hand: idle"

  step "9. remove with the service running, then purge, under systemd"
  ct systemctl enable mavlaunch.service 2>/dev/null || fail "systemctl enable"
  ct test -L /etc/systemd/system/multi-user.target.wants/mavlaunch.service || fail "enable made no link"
  main="$(prop MainPID)"
  ct dpkg -r mavlaunch </dev/null >"$work/ct-remove.log" 2>&1 || { cat "$work/ct-remove.log"; fail "dpkg -r in the container"; }
  [ "$(prop ActiveState)" = inactive ] || fail "remove did not stop the service: $(prop ActiveState)"
  ct kill -0 "$main" 2>/dev/null && fail "the daemon still runs after remove"
  ct journalctl -u mavlaunch --no-pager -o cat | grep -q 'Deactivated successfully\|Stopped mavlaunch' \
    || fail "the service did not stop cleanly"
  ct test -f "$CARRIER" && [ "$(ct ls "$STATE/runs")" = "$runs" ] || fail "remove lost the configuration or the state"
  say "removed: the running service stopped (SIGTERM, 'Deactivated successfully'); $CARRIER and $STATE kept"
  out="$(ct dpkg -P mavlaunch </dev/null 2>&1)" || { echo "$out"; fail "dpkg -P in the container"; }
  ct test ! -e /etc/mavlaunch || fail "purge left /etc/mavlaunch"
  ct test ! -e /etc/systemd/system/multi-user.target.wants/mavlaunch.service || fail "purge left the enablement link"
  [ "$(ct ls "$STATE/runs")" = "$runs" ] || fail "purge removed the state unasked"
  [ "$(prop LoadState)" = not-found ] || fail "systemd still knows the unit: $(prop LoadState)"
  say "purged: /etc/mavlaunch and the enablement link gone, systemd no longer knows the unit, the state kept; left on disk:"
  ct find /etc /usr /var/lib /run -name '*mavlaunch*' -not -path '/var/lib/dpkg/*' 2>/dev/null | sort | sed 's/^/     /'
}

container_stop() {
  ct systemctl poweroff --no-block >/dev/null 2>&1 || true
  for _ in $(seq 300); do kill -0 "$nspawn_pid" 2>/dev/null || break; sleep 0.1; done
  container_cleanup
  say "the container powered off; its overlay thrown away"
}

# Ends the container (ours, by its pid) and unmounts what we mounted.
container_cleanup() {
  if [ -n "$nspawn_pid" ] && kill -0 "$nspawn_pid" 2>/dev/null; then
    kill -TERM "$nspawn_pid" 2>/dev/null
    for _ in $(seq 100); do kill -0 "$nspawn_pid" 2>/dev/null || break; sleep 0.1; done
    kill -KILL "$nspawn_pid" 2>/dev/null
  fi
  [ -z "$nspawn_pid" ] || wait "$nspawn_pid" 2>/dev/null || true
  nspawn_pid=""
  leader=""
  if [ "$ct_mounted" -ge 2 ]; then umount "$ct_root/merged" 2>/dev/null || umount -l "$ct_root/merged"; fi
  if [ "$ct_mounted" -ge 1 ]; then umount "$ct_root" 2>/dev/null || umount -l "$ct_root"; fi
  ct_mounted=0
}

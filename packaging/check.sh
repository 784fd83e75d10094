#!/usr/bin/env bash
# The Debian package checked the way a robot is provisioned with it: built,
# linted, installed, run as the service it installs, upgraded, removed and
# purged. For a throwaway machine (CI): it installs what it needs with apt
# and removes the package, the users and the directories it made.
#
#   packaging/check.sh [--no-build]      (as root; --no-build: the release
#                                         binary is already built)
#
#  1. build the package (packaging/build-deb.sh); lintian: no errors, and
#     every warning explained in packaging/lintian-tags.txt
#  2. dpkg -i (quiet with no systemd running: nothing but dpkg's lines)
#  3. systemd-analyze verify on the installed unit
#  4. man pages render; bash completes `mavlaunch ab` to `abort`
#  5. the daemon started exactly as the installed unit's ExecStart says, as
#     its User/Group/SupplementaryGroups with its environment, umask and
#     directories (setpriv), READY=1 and WATCHDOG=1 on a notify socket of
#     ours; and, where this machine can boot systemd in a container
#     (systemd-nspawn over an overlay of this root), the unit itself
#     started by systemd: READY=1, the watchdog's pings, a frozen daemon
#     killed by the watchdog and restarted
#  6. a mission through that daemon with the installed carrier and mission
#  7. an operator added with `usermod -aG mavlaunch` reads `status` and
#     aborts; a user outside the group is refused
#  8. upgrade to a rebuilt package of a higher version: the state and an
#     edited carrier survive (in the container too, with the service
#     running: it keeps running, not restarted)
#  9. remove (in the container: the running service is stopped), then
#     purge: what is left is listed; the state stays unless
#     /etc/mavlaunch/purge-removes-state says otherwise
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
root="$(cd "$here/.." && pwd)"
cd "$root"
source "$here/check-lib.sh"

build=1
case "${1:-}" in
  --no-build) build=0 ;;
  "") ;;
  *) echo "usage: $0 [--no-build]" >&2; exit 2 ;;
esac

if [ "$(id -u)" != 0 ]; then
  [ -z "${CI:-}" ] || fail "CI must run this as root"
  echo "   skipped: the package check installs and purges a package, so it needs root"
  exit 0
fi
for p in /etc/mavlaunch /var/lib/mavlaunch /run/mavlaunch; do
  [ ! -e "$p" ] || fail "$p exists: this machine has mavlaunch's files already; not touching them"
done
if dpkg-query -W -f '${Status}' mavlaunch 2>/dev/null | grep -q installed; then
  fail "the package mavlaunch is installed here already; not touching it"
fi
getent passwd mavlaunch >/dev/null && had_user=1 || had_user=0

export DEBIAN_FRONTEND=noninteractive
need=()
for tool in lintian:lintian man:man-db systemd-analyze:systemd systemd-sysusers:systemd \
  systemd-tmpfiles:systemd setpriv:util-linux runuser:util-linux; do
  command -v "${tool%%:*}" >/dev/null 2>&1 || need+=("${tool#*:}")
done
[ -f /usr/share/bash-completion/bash_completion ] || need+=(bash-completion)
if [ ${#need[@]} -gt 0 ]; then
  echo "== installing ${need[*]}"
  apt-get update -qq
  apt-get install -y -qq --no-install-recommends "${need[@]}" >/dev/null
fi
# systemd-nspawn boots the unit for real; optional (step 5 says why not).
if ! command -v systemd-nspawn >/dev/null 2>&1; then
  apt-get install -y -qq --no-install-recommends systemd-container >/dev/null 2>&1 \
    || { apt-get update -qq && apt-get install -y -qq --no-install-recommends systemd-container >/dev/null 2>&1; } \
    || true
fi

work="$(mktemp -d /tmp/mavlaunch-deb-check.XXXXXX)"
chmod 0755 "$work"
trap cleanup EXIT

# ---- 1. build and lint ------------------------------------------------
step "1. build the package and lint it"
build_args=()
[ "$build" = 1 ] || build_args+=(--no-build)
cargo deb --version >/dev/null 2>&1 || say "installing cargo-deb first (cargo install: a few minutes)"
deb="$(packaging/build-deb.sh "${build_args[@]}" 2>"$work/build.log")" \
  || { cat "$work/build.log" >&2; fail "packaging/build-deb.sh"; }
version="$(dpkg-deb -f "$deb" Version)"
cp "$deb" "$work/mavlaunch_${version}.deb"
deb="$work/mavlaunch_${version}.deb"
# The upgrade: the same sources rebuilt, a binary rebuild's higher version.
deb2="$(packaging/build-deb.sh --no-build --deb-version "${version}+b1" 2>>"$work/build.log")" \
  || { cat "$work/build.log" >&2; fail "packaging/build-deb.sh (rebuild)"; }
cp "$deb2" "$work/mavlaunch_${version}+b1.deb"
deb2="$work/mavlaunch_${version}+b1.deb"
dpkg --compare-versions "${version}+b1" gt "$version" || fail "the rebuild's version is not higher"
say "built $(basename "$deb") ($(du -k "$deb" | cut -f1) kB) and $(basename "$deb2")"
lintian_check "$deb"

# ---- 2. install -------------------------------------------------------
step "2. dpkg -i"
dpkg -i "$deb" </dev/null >"$work/install.log" 2>&1 || { cat "$work/install.log"; fail "dpkg -i"; }
only_dpkg_lines "$work/install.log" "dpkg -i with no systemd running"
installed_files_check "$version"

# ---- 3. the installed unit --------------------------------------------
step "3. systemd-analyze verify /usr/lib/systemd/system/mavlaunch.service"
unit=/usr/lib/systemd/system/mavlaunch.service
out="$(systemd-analyze verify "$unit" 2>&1)" || { echo "$out"; fail "systemd-analyze verify"; }
if grep -F 'mavlaunch.service' <<<"$out"; then fail "systemd-analyze verify warns about the unit"; fi
say "verified (no warning names the unit)"

# ---- 4. man and completion --------------------------------------------
step "4. man pages and bash completion"
man_and_completion_check

# ---- 5-7 on this machine, without systemd -----------------------------
useradd --system --no-create-home --shell /usr/sbin/nologin mlcheck-op
useradd --system --no-create-home --shell /usr/sbin/nologin mlcheck-out
made_users+=(mlcheck-op mlcheck-out)
# As the README says to add an operator.
usermod -aG mavlaunch mlcheck-op

step "5. the daemon as the installed unit's ExecStart, User= and Group= say (setpriv)"
unit_settings "$unit"
start_as_unit
step "6. a mission through that daemon with the installed carrier"
as_op=(runuser -u mlcheck-op --)
run_mission "${as_op[@]}"
watchdog_kept_beating
step "7. the socket's group: an operator reads status and aborts; anyone else is refused"
access_check "${as_op[@]}"
stop_setpriv_daemon

# ---- 5-9 under systemd itself, where possible --------------------------
step "5. the unit under systemd (systemd-nspawn over an overlay of this root)"
if container_boot; then
  container_checks
  container_stop
  systemd_note="the unit itself ran under systemd (booted with systemd-nspawn): READY=1, watchdog pings, watchdog restart, upgrade with the service running, remove stopping it, purge"
else
  systemd_note="systemd could not run here ($container_why); only the setpriv emulation of the unit ran"
fi

# ---- 8. upgrade --------------------------------------------------------
step "8. upgrade to $(basename "$deb2") (state and an edited carrier survive)"
upgrade_check "$deb2" "${version}+b1"

# ---- 9. remove, purge --------------------------------------------------
step "9. remove, then purge"
remove_purge_check "$deb2"

step "done in ${SECONDS}s"
say "systemd: $systemd_note"

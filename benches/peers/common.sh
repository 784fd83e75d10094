# Sourced by the peer scripts that run stock clients against a mavlaunch
# simulator: the workspace `root`, the git-ignored `work` folder
# (benches/peers/work/), and these helpers.
#
#   peer_help
#       prints the calling script's header comment (its usage).
#   peer_bin_args N "$@"
#       the arguments of a script that takes --bin PATH (and --help) and
#       at most N others: sets `bin` (empty without --bin) and `args`.
#   peer_venv NAME 'mod_a, mod_b' PIP-ARGS...
#       the virtualenv work/NAME, PIP-ARGS installed into it unless its
#       python already imports the modules; sets `venv` and `py`.
#   peer_bin
#       `bin` as given (--bin), else the release binary built now.
#   need_root_and_ip WHO WHAT
#       exits 2 (WHO: needs root and iproute2 for WHAT) unless both.

peers="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
root="$(cd "$peers/../.." && pwd)"
work="$peers/work"
mkdir -p "$work"

peer_help() { awk 'NR > 1 && /^#/ { print; next } NR > 1 { exit }' "$0"; }

peer_bin_args() {
  local most="$1"
  shift
  bin=""
  args=()
  while [ $# -gt 0 ]; do
    case "$1" in
      --bin) bin="$2"; shift 2 ;;
      -h|--help) peer_help; exit 0 ;;
      -*) echo "unknown option: $1" >&2; exit 2 ;;
      *) args+=("$1"); shift ;;
    esac
  done
  if [ "${#args[@]}" -gt "$most" ]; then
    echo "unknown argument: ${args[$most]}" >&2
    exit 2
  fi
}

peer_venv() {
  local name="$1" modules="$2"
  shift 2
  venv="$work/$name"
  py="$venv/bin/python"
  if [ ! -x "$py" ] || ! "$py" -c "import $modules" 2>/dev/null; then
    echo "== installing $* into $venv"
    python3 -m venv "$venv"
    "$venv/bin/pip" install --quiet --disable-pip-version-check "$@"
  fi
}

peer_bin() {
  if [ -z "${bin:-}" ]; then
    echo "== cargo build --release"
    (cd "$root" && cargo build --quiet --release --bin mavlaunch)
    bin="${CARGO_TARGET_DIR:-$root/target}/release/mavlaunch"
  fi
}

need_root_and_ip() {
  if [ "$(id -u)" != 0 ] || ! command -v ip >/dev/null 2>&1; then
    echo "$1: needs root and iproute2 (ip) for $2" >&2
    exit 2
  fi
}

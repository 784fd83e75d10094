#!/usr/bin/env bash
# Builds the Debian package: target/debian/mavlaunch_<version>_<arch>.deb.
#
#   packaging/build-deb.sh [--no-build] [--deb-version VERSION]
#
# 1. `cargo build --release` (skipped with --no-build: the release binary
#    must then be there);
# 2. the man pages and shell completions from that binary's own command
#    line (`mavlaunch package-assets`, hidden), the pages gzipped;
# 3. `cargo deb --no-build --strip` from [package.metadata.deb] in
#    Cargo.toml (installs cargo-deb with `cargo install` when it is
#    missing). --deb-version replaces the package version (the check's
#    upgrade uses a rebuild's `+b1`).
#
# Prints the .deb's path last.
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
cd "$root"

CARGO_DEB_VERSION=3.8.0
build=1
deb_version=""
while [ $# -gt 0 ]; do
  case "$1" in
    --no-build) build=0; shift ;;
    --deb-version) deb_version="$2"; shift 2 ;;
    -h|--help) sed -n '2,15p' "$0"; exit 0 ;;
    *) echo "usage: $0 [--no-build] [--deb-version VERSION]" >&2; exit 2 ;;
  esac
done

if ! cargo deb --version >/dev/null 2>&1; then
  echo "== installing cargo-deb $CARGO_DEB_VERSION" >&2
  cargo install --quiet --locked cargo-deb --version "$CARGO_DEB_VERSION" >&2
fi

target_dir="$(cargo metadata --format-version 1 --no-deps \
  | python3 -c 'import json, sys; print(json.load(sys.stdin)["target_directory"])')"
bin="$target_dir/release/mavlaunch"
if [ "$build" = 1 ]; then
  cargo build --quiet --release >&2
fi
[ -x "$bin" ] || { echo "$0: no $bin (build it, or drop --no-build)" >&2; exit 1; }

# cargo-deb reads these as target/release/package-assets/..., whatever
# the target directory is.
assets="$target_dir/release/package-assets"
rm -rf "$assets"
"$bin" package-assets "$assets" >&2
gzip -9n "$assets"/man/*.1

args=(--no-build --strip)
[ -n "$deb_version" ] && args+=(--deb-version "$deb_version")
# cargo-deb prints the package's path on stdout.
deb="$(cargo deb "${args[@]}" | tail -n 1)"
[ -f "$deb" ] || { echo "$0: cargo deb made no package ($deb)" >&2; exit 1; }
echo "$deb"

#!/usr/bin/env bash
# Put handteach into the current user's desktop menu (no root needed).
#   packaging/install-desktop-entry.sh                      install, starting this checkout through uv
#   packaging/install-desktop-entry.sh --bundle DIR         install, starting the standalone bundle in DIR
#                                                           (made by packaging/build.sh: dist/handteach)
#   packaging/install-desktop-entry.sh --remove             take it out again
set -euo pipefail
project=$(cd "$(dirname "$0")/.." && pwd)
data_home=${XDG_DATA_HOME:-$HOME/.local/share}
apps="$data_home/applications"
icons="$data_home/icons/hicolor/scalable/apps"

if [ "${1:-}" = "--remove" ]; then
  rm -f "$apps/handteach.desktop" "$icons/handteach.svg"
  echo "removed the handteach menu entry"
  exit 0
fi

if [ "${1:-}" = "--bundle" ]; then
  bundle=${2:-}
  if [ -z "$bundle" ] || [ ! -x "$bundle/handteach" ]; then
    echo "--bundle needs the bundle's folder, with its handteach executable inside (got '${bundle}')" >&2
    exit 1
  fi
  bundle=$(cd "$bundle" && pwd)
  exec_line="\"$bundle/handteach\""
else
  uv_bin=$(command -v uv || true)
  if [ -z "$uv_bin" ]; then
    echo "uv is not on PATH: install it first (pip install uv), or use --bundle DIR" >&2
    exit 1
  fi
  # The menu starts the app from this checkout through uv, as `uv run handteach` does.
  exec_line="$uv_bin run --project \"$project\" handteach"
fi
mkdir -p "$apps" "$icons"
cp "$project/resources/icons/handteach.svg" "$icons/handteach.svg"
sed "s|@EXEC@|${exec_line//|/\\|}|" "$project/packaging/handteach.desktop.in" > "$apps/handteach.desktop"
chmod 644 "$apps/handteach.desktop"
command -v update-desktop-database >/dev/null && update-desktop-database "$apps" 2>/dev/null || true
echo "installed $apps/handteach.desktop"

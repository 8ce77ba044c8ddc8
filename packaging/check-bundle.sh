#!/usr/bin/env bash
# Check a built bundle the way an operator without Python would run it: copied elsewhere, with a
# clean environment (no uv, no venv, no project folder); any traceback fails the check.
#   bash packaging/check-bundle.sh dist/handteach [VIDEO]
set -euo pipefail
bundle=$(cd "${1:-dist/handteach}" && pwd)
project=$(cd "$(dirname "$0")/.." && pwd)
video=${2:-$project/../shared/data/mediapipe_samples_hand.mp4}
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
cp -a "$bundle" "$work/handteach"
cp "$video" "$work/clip.mp4"
cd "$work"
run() { env -i PATH=/usr/bin:/bin HOME="$work/home" "$work/handteach/handteach" "$@"; }
mkdir -p home
echo "== --version";  run --version
test -f "$work/handteach/_internal/handteach/devices/ros/agent.py"   # run by the system's ROS Python
echo "== track";      run track clip.mp4 --fast --json | tee track.json
grep -q '"detected": [1-9]' track.json
echo "== validate";   run validate --cycles 2 --json > validate.json; tail -c 400 validate.json; echo
grep -q '"successes": 2' validate.json
echo "== teleop (Panda, Cartesian retargeting: PIQP)"
run teleop --source demo --robot panda --device sim --mapping cartesian --duration 3 --json | tee teleop.json
grep -q '"commands": [1-9]' teleop.json
echo "== gui";        env -i PATH=/usr/bin:/bin HOME="$work/home" xvfb-run -a -s "-screen 0 1600x1000x24" \
                        "$work/handteach/handteach" gui --screenshot "$work/window.png" --quit-after 8 2> gui.err
test -s "$work/window.png"
if grep -q "Traceback" gui.err; then cat gui.err >&2; echo "the window raised an exception" >&2; exit 1; fi
echo "bundle checks passed ($(du -sh "$work/handteach" | cut -f1))"

#!/usr/bin/env bash
# Build the standalone one-folder bundle dist/handteach/ (its executable: dist/handteach/handteach).
#   bash packaging/build.sh            build
#   bash packaging/build.sh --check    build, then run the bundle's checks (packaging/check-bundle.sh)
# PyInstaller runs inside the project's locked environment (uv run --with), so the bundle carries
# exactly the versions in uv.lock. Nothing is downloaded at run time: the MediaPipe models, the
# arms' URDFs and meshes, pybullet_data's Panda, the resources and Qt's xcb plugin are inside, and
# the ROS agent as a script file (the system's ROS Python runs it, not the bundle).
set -euo pipefail
cd "$(dirname "$0")/.."
started=$(date +%s)
rm -rf build/pyinstaller dist/handteach
# of pybullet_data's 140 MB only the Panda is used (robots/panda/profile.toml)
pybullet_data=$(uv run python -c "import pybullet_data; print(pybullet_data.getDataPath())")
# Qt modules the window never imports: leaving them out keeps the bundle a few hundred MB smaller.
qt_unused=(QtWebEngineCore QtWebEngineWidgets QtWebEngineQuick QtQuick QtQuick3D QtQml QtPdf QtPdfWidgets
           QtMultimedia QtMultimediaWidgets QtCharts QtDataVisualization QtGraphs Qt3DCore Qt3DRender
           QtBluetooth QtNfc QtPositioning QtLocation QtSensors QtSerialPort QtWebSockets QtWebChannel
           QtRemoteObjects QtScxml QtSql QtTest QtDesigner QtHelp QtSpatialAudio QtTextToSpeech QtVirtualKeyboard)
excludes=()
for m in "${qt_unused[@]}"; do excludes+=(--exclude-module "PySide6.$m"); done
# mediapipe's model_maker and the training stacks it mentions are not used by Hands (its solutions import tasks)
for m in tensorflow torch jax jaxlib mediapipe.model_maker matplotlib.tests numpy.tests scipy.tests IPython notebook tkinter; do
  excludes+=(--exclude-module "$m")
done
uv run --with "pyinstaller>=6.10" pyinstaller \
  --noconfirm --onedir --name handteach \
  --distpath dist --workpath build/pyinstaller --specpath build/pyinstaller \
  --collect-submodules handteach \
  --collect-data mediapipe --collect-binaries mediapipe \
  --hidden-import mediapipe.python.solutions.hands \
  --hidden-import mediapipe.python.solutions.drawing_utils \
  --hidden-import pybullet_data \
  --add-data "$pybullet_data/franka_panda:pybullet_data/franka_panda" \
  --collect-all pinocchio --collect-all coal \
  --collect-all piqp \
  --add-data "$PWD/robots:handteach/_share/robots" \
  --add-data "$PWD/resources:handteach/_share/resources" \
  --add-data "$PWD/app/handteach/devices/ros/agent.py:handteach/devices/ros" \
  "${excludes[@]}" \
  packaging/handteach_bundle_main.py
size=$(du -sh dist/handteach | cut -f1)
echo "built dist/handteach/handteach ($size) in $(( $(date +%s) - started )) s"
if [ "${1:-}" = "--check" ]; then
  bash packaging/check-bundle.sh dist/handteach
fi

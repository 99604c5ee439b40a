#!/usr/bin/env bash
# The apt route's build and test, here with colcon from PyPI (README "apt ROS 2 Jazzy with
# colcon"): build both packages in a scratch workspace, run one node from install/ to its ready
# line, and `colcon test` a short selection. colcon pins setuptools < 80, the venv's is newer, so
# colcon lives in a venv of its own (.colcon-venv) that sees the project venv's packages.
set -euo pipefail
repo=$(cd "$(dirname "$0")/.." && pwd)
venv=$repo/.venv
colcon_venv=$repo/.colcon-venv
colcon=$colcon_venv/bin/colcon
if [ ! -x "$colcon" ]; then
    echo 'colcon check: installing colcon into .colcon-venv (about 30 s, once)'
    python=$("$venv/bin/python" -c 'import sys; print(sys._base_executable)')
    "$python" -m venv "$colcon_venv"
    "$colcon_venv/bin/pip" install -q 'colcon-common-extensions==0.3.0' 'colcon-core==0.21.3'
    # After colcon's own packages: the project venv (rclpy, numpy, pytest plugins), with its
    # .pth files (ros-wheels-bootstrapper), for the build's Python and for colcon test.
    site=$("$venv/bin/python" -c 'import sysconfig; print(sysconfig.get_path("purelib"))')
    colcon_site=$("$colcon_venv/bin/python" -c 'import sysconfig; print(sysconfig.get_path("purelib"))')
    echo "import site; site.addsitedir('$site')" > "$colcon_site/zz_vsa_ros_venv.pth"
fi
ws=$(mktemp -d "${TMPDIR:-/tmp}/vsa_colcon_check.XXXXXX")
trap 'rm -rf "$ws"' EXIT
mkdir -p "$ws/src/vsa_ros"
# The working tree as a clone would have it (tracked and new files, nothing ignored).
(cd "$repo" && git ls-files --cached --others --exclude-standard -z | tar -cf - --null -T -) |
    tar -xf - -C "$ws/src/vsa_ros"
cd "$ws"
export PATH="$venv/bin:$PATH"
export AMENT_PREFIX_PATH=${AMENT_PREFIX_PATH:-$venv} CMAKE_PREFIX_PATH=${CMAKE_PREFIX_PATH:-$venv}
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST ROS_LOG_DIR=$ws/ros_log ROS_DOMAIN_ID=103
"$colcon" build --base-paths src/vsa_ros src/vsa_ros/vsa_interfaces --event-handlers console_cohesion-
set +u
# shellcheck disable=SC1091
source install/setup.bash
set -u
# One node from the install space (its console script, with the venv's interpreter).
"$venv/bin/python" install/vsa_ros/lib/vsa_ros/stiffness_shaper > shaper.log 2>&1 &
pid=$!
for _ in $(seq 1 300); do
    grep -q 'stiffness_shaper ready' shaper.log && break
    kill -0 "$pid" 2>/dev/null || break
    sleep 0.1
done
kill -INT "$pid" 2>/dev/null || true
wait "$pid" || { cat shaper.log; echo 'colcon check: stiffness_shaper from install/ failed'; exit 1; }
grep -q 'stiffness_shaper ready' shaper.log || { cat shaper.log; exit 1; }
echo 'colcon check: stiffness_shaper from install/ ready and stopped cleanly'
"$colcon" test --base-paths src/vsa_ros src/vsa_ros/vsa_interfaces --packages-select vsa_ros \
    --event-handlers console_cohesion- \
    --pytest-args test/core/test_timebase.py test/core/test_joint_naming.py \
    test/system/test_urdf_tool.py test/system/test_package_xml.py
"$colcon" test-result --verbose
echo 'colcon check: build, install-space node and colcon test passed'

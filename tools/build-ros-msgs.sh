#!/usr/bin/env bash
# Generates the rclpy message packages of our own types, msgs/abot_msgs and msgs/std/unitree_go,
# with ROS 2's generators (rosidl, from the wheels in requirements.txt) and installs them into
# .venv, the prefix the ROS 2 wheels live in. The sim node (rclpy) needs them. Run by
# tools/setup-python.sh; does nothing while its inputs are unchanged.
set -euo pipefail
cd "$(dirname "$0")/.."
venv="$PWD/.venv"
packages=(msgs/std/unitree_go msgs/abot_msgs)
stamp="$venv/.ros-msgs.sha"
want=$(cat requirements.txt "$0" $(find "${packages[@]}" -type f | sort) | sha256sum | cut -d' ' -f1)
[ "$(cat "$stamp" 2>/dev/null)" = "$want" ] && exit 0

# The wheels' exported CMake targets name the include folders of the machine that built them
# (/opt/python/cp311-cp311/...), which CMake refuses as missing: point them at this interpreter's.
# (A fault of the wheels' packaging, to be reported to their maintainers.)
include=$("$venv/bin/python" -c 'import sysconfig; print(sysconfig.get_paths()["include"])')
purelib=$("$venv/bin/python" -c 'import sysconfig; print(sysconfig.get_paths()["purelib"])')
{ grep -rlZ --include="*.cmake" /opt/python/cp311-cp311/ "$venv/share" || true; } | xargs -0 -r sed -i \
  -e "s#/opt/python/cp311-cp311/include/python3.11#$include#g" \
  -e "s#/opt/python/cp311-cp311/lib/python3.11/site-packages#$purelib#g"

export PATH="$venv/bin:$PATH" AMENT_PREFIX_PATH="$venv" CMAKE_PREFIX_PATH="$venv"
for package in "${packages[@]}"; do
  build="$venv/build/$(basename "$package")"
  rm -rf "$build" && mkdir -p "$build"
  cmake -S "$package" -B "$build" -G Ninja -Wno-dev --log-level=WARNING \
    -DCMAKE_INSTALL_PREFIX="$venv" -DCMAKE_BUILD_TYPE=Release -DBUILD_TESTING=OFF \
    -DPython3_EXECUTABLE="$venv/bin/python" > "$build.log" 2>&1 || { cat "$build.log"; exit 1; }
  ninja -C "$build" install >> "$build.log" 2>&1 || { tail -50 "$build.log"; exit 1; }
done
echo "$want" > "$stamp"
echo "rclpy messages of ${packages[*]} installed in $venv"

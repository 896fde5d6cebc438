#!/usr/bin/env bash
# The tests, on a fresh machine: installs what they need and is missing, then
# runs `cargo test --release --locked` (extra arguments go to cargo test).
#   - python3: the independent references in tests/reference/;
#   - PyPI's mcap + mcap-ros2-support: the ROS 2 bag writer tests/rosbag.rs reads;
#   - PyPI's cyclonedds (Eclipse Cyclone DDS): the ROS 2 peer of tests/ros2.rs;
#   - Debian's chromium: the browser that tests/report_html.rs opens reports in.
# System packages need root (or sudo) and apt-get; without them the script says
# what to install and stops.
set -euo pipefail
cd "$(dirname "$0")/.."
command -v cargo >/dev/null || { echo "needs the Rust toolchain: https://rustup.rs"; exit 1; }
sudo=""
[ "$(id -u)" -eq 0 ] || sudo="sudo"
apt_install() {
  if command -v apt-get >/dev/null && { [ -z "$sudo" ] || command -v sudo >/dev/null; }; then
    $sudo apt-get update -qq
    DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -qq "$@" >/dev/null
  else
    echo "the tests need $*: install it (Debian: apt-get install $*)"; exit 1
  fi
}
command -v python3 >/dev/null || apt_install python3 python3-pip
python3 -c "import mcap_ros2" 2>/dev/null ||
  python3 -m pip install -q mcap mcap-ros2-support 2>/dev/null ||
  python3 -m pip install -q --user mcap mcap-ros2-support
python3 -c "import cyclonedds" 2>/dev/null ||
  python3 -m pip install -q cyclonedds 2>/dev/null ||
  python3 -m pip install -q --user cyclonedds
command -v chromium >/dev/null || apt_install chromium
cargo test --release --locked "$@"

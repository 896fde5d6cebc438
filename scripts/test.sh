#!/usr/bin/env bash
# The tests, on a fresh machine: installs what they need and is missing, then
# runs `cargo test --release --locked` (extra arguments go to cargo test).
#   - python3: the independent references in tests/reference/;
#   - PyPI's mcap + mcap-ros2-support and rosbags (the two ROS 2 bag
#     writers tests/rosbag.rs reads; lz4 and zstandard for compressed bags)
#     and cyclonedds (Eclipse Cyclone DDS, the ROS 2 peer of tests/ros2.rs),
#     eclipse-zenoh + cbor2 (the hostile fleet member of tests/robot.rs),
#     in a virtual environment under target/peers;
#   - Debian's chromium: the browser that tests/report_html.rs opens reports in;
#   - Debian's qemu-user (on x86-64): the SIMD kernels' tests run again on
#     emulated CPUs of each level the dispatch can pick (src/models/simd.rs).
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
# The Python peers go into a virtual environment of their own (target/peers),
# which the tests find first on PATH; no system package is touched.
peers="$PWD/target/peers"
if ! "$peers/bin/python3" -m pip --version >/dev/null 2>&1; then
  # (A venv made without Debian's python3-venv has no pip: made again.)
  rm -rf "$peers"
  python3 -m venv "$peers" 2>/dev/null || { rm -rf "$peers"; apt_install python3-venv; python3 -m venv "$peers"; }
fi
"$peers/bin/python3" -c "import mcap_ros2, cyclonedds, rosbags, lz4, zstandard, zenoh, cbor2" 2>/dev/null ||
  "$peers/bin/python3" -m pip install -q mcap==1.6.0 mcap-ros2-support==0.6.0 cyclonedds==11.0.1 \
    rosbags==0.11.9 lz4==4.4.5 zstandard==0.25.0 eclipse-zenoh==1.10.2 cbor2==6.3.0
export PATH="$peers/bin:$PATH"
command -v chromium >/dev/null || apt_install chromium
[ "$(uname -m)" != x86_64 ] || command -v qemu-x86_64 >/dev/null || apt_install qemu-user
cargo test --release --locked "$@"

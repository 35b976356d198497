#!/usr/bin/env bash
# Installs the Debian 12 packages gea needs that are not installed yet.
#   tools/deps.sh          build, test and example dependencies
#   tools/deps.sh --peers  also the benchmark peers (libtorch, FAISS, oneDNN)
#   tools/deps.sh --golden also PyTorch, h5py and protobuf for regenerating tests/data, and
#                          OpenCV's Python bindings for the Python baseline of the data benchmarks
set -euo pipefail
packages=(g++ cmake make git libeigen3-dev nlohmann-json3-dev catch2 libbenchmark-dev
          libopenblas-dev libopencv-dev clang-14 libclang-rt-14-dev libhdf5-dev zlib1g-dev
          libopenmpi-dev openmpi-bin)
packages+=(libmujoco-dev gnuplot-nox)  # examples/mujoco_agent: the simulator and its plots
for arg in "$@"; do
  case "$arg" in
    --peers) packages+=(libtorch-dev libfaiss-dev libdnnl-dev) ;;
    --golden) packages+=(python3-torch python3-numpy python3-h5py python3-protobuf python3-opencv) ;;
    *) echo "tools/deps.sh: unknown option $arg" >&2; exit 2 ;;
  esac
done
missing=()
for p in "${packages[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if [ ${#missing[@]} -eq 0 ]; then
  exit 0
fi
sudo=""
[ "$(id -u)" -eq 0 ] || sudo="sudo"
echo "tools/deps.sh: installing ${missing[*]}"
$sudo apt-get update -qq
DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -qq --no-install-recommends "${missing[@]}"

#!/usr/bin/env bash
# Install what `cargo build --features mpi` needs on Debian/Ubuntu: Open MPI (headers,
# libraries, mpicc, mpirun), libclang (bindgen, used by the `mpi` crate to read mpi.h) and
# pkg-config. Idempotent: does nothing when everything is already there. Needs root (or
# sudo) for apt-get.
set -euo pipefail
packages=(libopenmpi-dev openmpi-bin libclang-dev pkg-config)
missing=()
for p in "${packages[@]}"; do
    if ! dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed"; then
        missing+=("$p")
    fi
done
if [ ${#missing[@]} -eq 0 ]; then
    echo "install-mpi: already installed: ${packages[*]}"
else
    if ! command -v apt-get >/dev/null; then
        echo "install-mpi: no apt-get here; install Open MPI (mpicc, mpirun), libclang and pkg-config with this system's package manager" >&2
        exit 1
    fi
    sudo=""
    if [ "$(id -u)" -ne 0 ]; then
        sudo="sudo"
    fi
    echo "install-mpi: installing ${missing[*]}"
    $sudo apt-get update -qq
    DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -qq --no-install-recommends "${missing[@]}"
fi
mpicc -show >/dev/null
mpirun --version | head -n 1

#!/usr/bin/env bash
# The tests: `cargo test --workspace` (arguments are passed on), with Mesa's software Vulkan
# adapter (lavapipe, Debian's mesa-vulkan-drivers) installed first where no Vulkan driver is,
# so that the GPU tests run on a machine without a GPU. Without a driver they print
# `skipped: no GPU adapter …`; PRIORMAP_REQUIRE_GPU=1 (CI) makes that a failure. Python 3
# with venv is installed the same way where it is missing: the tests that compare with
# independent tools (evo's ATE/RPE, sessions written by rosbags and the mcap library) share one
# virtual environment from PyPI (tools/tests/py/requirements.txt), made here beside the build
# so that its downloads do not hold up the tests, and say they were skipped without one.
set -euo pipefail
cd "$(dirname "$0")/.."
has_vulkan() {
    ldconfig -p 2>/dev/null | grep 'libvulkan\.so\.1' >/dev/null && {
        compgen -G '/usr/share/vulkan/icd.d/*.json' >/dev/null ||
            compgen -G '/etc/vulkan/icd.d/*.json' >/dev/null
    }
}
if ! has_vulkan; then
    if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
        echo "installing a software Vulkan adapter for the GPU tests (mesa-vulkan-drivers)"
        apt-get update -qq
        DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends \
            mesa-vulkan-drivers libvulkan1 >/dev/null
    else
        echo "note: no Vulkan driver and not root: the GPU tests will say they were skipped"
    fi
fi
if ! python3 -c 'import venv, ensurepip' >/dev/null 2>&1; then
    if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
        echo "installing Python 3 with venv for the tests against evo, rosbags and mcap"
        # Not fatal: without it those tests say they were skipped.
        { apt-get update -qq &&
            DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends \
                python3 python3-venv python3-pip >/dev/null; } ||
            echo "note: could not install Python 3 venv: the tests against evo and rosbags will say they were skipped"
    else
        echo "note: no Python 3 venv and not root: the tests against evo and rosbags will say they were skipped"
    fi
fi
# Mesa warns on every adapter it opens when there is no private runtime folder.
if [ -z "${XDG_RUNTIME_DIR:-}" ] || [ ! -d "$XDG_RUNTIME_DIR" ]; then
    XDG_RUNTIME_DIR="$(mktemp -d)"
    export XDG_RUNTIME_DIR
    chmod 700 "$XDG_RUNTIME_DIR"
fi
# The Python tools install while the tests compile; the tests find them ready.
venv="${CARGO_TARGET_DIR:-target}/tmp/py"
mkdir -p "$(dirname "$venv")"
tools/tests/py/make_venv.sh "$venv" >"$venv.log" 2>&1 &
venv_job=$!
cargo test --workspace --no-run "$@" || { kill "$venv_job" 2>/dev/null; exit 1; }
wait "$venv_job" || echo "note: the Python tools did not install (see $venv.log); the tests will try again, or say they were skipped"
exec cargo test --workspace "$@"

# Sourced by every script: where the MuJoCo and ONNX Runtime libraries live (from the PyPI wheels that
# scripts/setup installs into .venv), for the build (MUJOCO_DYNAMIC_LINK_DIR) and at run time.
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
export G1RT_ROOT="$ROOT"
export G1RT_LIB_DIR="$ROOT/build/lib"
export MUJOCO_DYNAMIC_LINK_DIR="$G1RT_LIB_DIR"
export ORT_DYLIB_PATH="$G1RT_LIB_DIR/libonnxruntime.so.1.31.1"
export LD_LIBRARY_PATH="$G1RT_LIB_DIR${LD_LIBRARY_PATH:+:$LD_LIBRARY_PATH}"
export G1RT_BIN_DIR="$ROOT/target/release"
# Head cameras render offscreen through EGL (Mesa's llvmpipe on a machine without a GPU): the sim opens
# an EGL device itself; these make anything else that picks a GL platform (MuJoCo's Python tools) agree.
export MUJOCO_GL="${MUJOCO_GL:-egl}"
export EGL_PLATFORM="${EGL_PLATFORM:-surfaceless}"

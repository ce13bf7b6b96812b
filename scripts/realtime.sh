# What the real-time scripts share (sourced by soak.sh and rt-load.sh, not run):
#
#   source "$(dirname "$0")/realtime.sh" DEFAULT_DURATION_S DEFAULT_OUT_DIR "$@"
#
# From the checkout's root: `duration` and `out` from the script's arguments
# (else the defaults), `out` made, `bin` holding a release build (built if
# missing), and `launch_realtime ARGS...`: `hmc launch` in real time with
# learning on for `duration` seconds, with ARGS.
cd "$(dirname "${BASH_SOURCE[0]}")/.."
duration="${3:-$1}"
out="${4:-$2}"
bin="${CARGO_TARGET_DIR:-target}/release"
[ -x "$bin/hmc" ] || cargo build --release
mkdir -p "$out"

launch_realtime() {
  RUST_LOG=warn "$bin/hmc" launch --clock realtime --duration "$duration" --learning on "$@"
}

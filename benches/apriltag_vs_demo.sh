#!/usr/bin/env bash
# This project's AprilTag detector against the C library's own `apriltag_demo`, built from the
# very source apriltag-sys compiles, on the same PGM frames with the same parameters (one thread,
# decimate 1, no blur, edges refined, 1 corrected bit), the two run in turns.
#
#   benches/apriltag_vs_demo.sh [ROUNDS] [ITERS]     (defaults 5 rounds of 3 iterations)
#
# Each round runs apriltag_demo over every frame ITERS times, then ours the same way. Printed:
# per frame, the median over all runs of each side, milliseconds, and their ratio; then the
# totals. Both sides time the detection call only (the demo its own timeprofile, ours one
# `Detector::detect`, which includes the two IPPE poses per tag). WORK_DIR keeps the build and
# frames (default: a fresh temporary directory).
set -euo pipefail
rounds=${1:-5}
iters=${2:-3}
root=$(cd "$(dirname "$0")/.." && pwd)
work=${WORK_DIR:-$(mktemp -d)}
target=${CARGO_TARGET_DIR:-$root/target}

# The bundled source of the apriltag-sys this crate builds against.
sys_dir=$(cd "$root" && cargo metadata --offline --format-version 1 | python3 -c '
import json, os, sys
m = json.load(sys.stdin)
p = [p for p in m["packages"] if p["name"] == "apriltag-sys"][0]
print(os.path.dirname(p["manifest_path"]))')
src=$sys_dir/apriltag-src
[ -f "$src/example/apriltag_demo.c" ] || { echo "no apriltag_demo.c under $src" >&2; exit 1; }

# The flags cc-rs gives the library in a release build (read from its objects' DW_AT_producer).
cflags="-O3 -ffunction-sections -fdata-sections -fPIC -fno-omit-frame-pointer -m64"
demo=$work/apriltag_demo
if [ ! -x "$demo" ]; then
  lib=$(ls "$src"/*.c "$src"/common/*.c | grep -v apriltag_pywrap.c)
  # shellcheck disable=SC2086
  cc $cflags -w -I"$src" $lib "$src/example/apriltag_demo.c" -o "$demo" -lpthread -lm
fi
(cd "$root" && cargo build --release --example apriltag_frames >&2)
ours=$target/release/examples/apriltag_frames
mkdir -p "$work/frames"
"$ours" write "$work/frames"

run_kind() { # KIND DEMO_FAMILY
  local kind=$1 family=$2 files
  files=$(ls "$work"/frames/"$kind"-*.pgm)
  : > "$work/$kind.demo"
  : > "$work/$kind.ours"
  for _ in $(seq "$rounds"); do
    # shellcheck disable=SC2086
    "$demo" -q -f "$family" -t 1 -x 1.0 -b 0.0 -a 1 -i "$iters" $files |
      awk '/image: /{f=$3; next} f!="" && NF>=12 {print f, $(NF-1); f=""}' >> "$work/$kind.demo"
    # shellcheck disable=SC2086
    "$ours" time "$kind" "$iters" $files | awk '{print $1, $2}' >> "$work/$kind.ours"
  done
  python3 - "$kind" "$work/$kind.demo" "$work/$kind.ours" <<'PY'
import statistics, sys, os
kind, demo_path, ours_path = sys.argv[1:]
def read(path):
    t = {}
    for line in open(path):
        f, ms = line.split()
        t.setdefault(os.path.basename(f), []).append(float(ms))
    return t
demo, ours = read(demo_path), read(ours_path)
print(f"{kind}: frame, apriltag_demo ms, ours ms, ours / demo (medians)")
td = to = 0.0
for f in sorted(demo):
    d, o = statistics.median(demo[f]), statistics.median(ours[f])
    td, to = td + d, to + o
    print(f"  {f:24} {d:8.3f} {o:8.3f} {o / d:6.3f}")
n = len(demo)
print(f"  {'mean per frame':24} {td / n:8.3f} {to / n:8.3f} {to / td:6.3f}")
PY
}
run_kind apriltag-48h12 tagCustom48h12
run_kind apriltag-36h11 tag36h11

#!/usr/bin/env bash
# This project's WhyCode against the original C++ (CWhycode::processImage) on the same 24 PGM
# frames, one thread, interleaved rounds (ours, theirs, ours, theirs, ...), medians reported.
#
#   benches/whycode_vs_original.sh [--driver PATH] [--rounds N] [--repeats N] [--frames DIR]
#
# The frames are the `detect/whycode/960x720/frames24` bench's (8 views of a landing on a dark,
# the default and a bright floor); the bench writes them to DIR (default: a temporary directory)
# with `scene.txt` = "marker_diameter_m fx fy cx cy".
#
# The original is under a non-commercial licence, so it is never part of this repository: bring
# your own build and a driver binary, and pass its path with --driver. The driver's contract:
#
#   DRIVER DIAMETER_M FX FY CX CY REPEATS FRAME.pgm...
#   prints one line per frame: "FILE FULL_MS TRACK_MS FOUND"
#
# FULL_MS is the median over REPEATS of the first processImage call of a fresh CWhycode (8 id
# bits, 720 id samples, Hamming 1, identify on, one marker, min size 30, the camera's K and no
# distortion, no drawing), after one call on a white frame of the same size so that its buffers
# exist and its threshold is the initial 128. FOUND is how many markers that call found (the
# original's sweep may need more calls). TRACK_MS is a call on the same frame once the marker has
# been found (tracking). The library keeps static buffers across instances, so run each repeat in
# a fresh process; it paints into its input, so hand it a fresh copy of the frame before each
# call, outside the timed region. A driver is about 80 lines of C++ over the library's public
# headers (CWhycode, CRawImage with bpp 1, Parameters), linked with the library and OpenCV.
#
# Without --driver the script compares with the figures measured for issue 13 on its frames:
# 4.15 ms (full search) and 0.065 ms (tracking).
set -euo pipefail

driver=""
rounds=3
repeats=15
frames=""
while [ $# -gt 0 ]; do
    case "$1" in
        --driver) driver="$2"; shift 2 ;;
        --rounds) rounds="$2"; shift 2 ;;
        --repeats) repeats="$2"; shift 2 ;;
        --frames) frames="$2"; shift 2 ;;
        -h|--help) awk 'NR > 1 && /^#/ { print; next } NR > 1 { exit }' "$0"; exit 0 ;;
        *) echo "unknown argument: $1 (see --help)" >&2; exit 2 ;;
    esac
done
if [ -n "$driver" ] && [ ! -x "$driver" ]; then
    echo "--driver $driver is not an executable" >&2
    exit 2
fi
if [ -z "$frames" ]; then
    frames="$(mktemp -d)"
    trap 'rm -rf "$frames"' EXIT
fi
cd "$(dirname "$0")/.."

# Criterion's "time: [lo mid hi]" line after a bench id, as milliseconds (the middle estimate).
criterion_ms() {
    awk -v id="$1" '
        $1 == id { found = 1; if (NF > 1 && $2 == "time:") { line = $0 } next }
        found && /time:/ { line = $0 }
        found && line != "" {
            sub(/.*\[/, "", line); split(line, f, " ")
            v = f[3]; u = f[4]
            if (u == "ns") v /= 1e6; else if (u == "µs" || u == "us") v /= 1e3; else if (u == "s") v *= 1e3
            printf "%.4f\n", v; exit
        }'
}

# The median of the numbers on stdin.
median() {
    sort -g | awk '{ a[NR] = $1 } END { if (NR == 0) exit 1; print (NR % 2) ? a[(NR + 1) / 2] : (a[NR / 2] + a[NR / 2 + 1]) / 2 }'
}

ours_full=(); ours_track=(); theirs_full=(); theirs_track=()
for round in $(seq 1 "$rounds"); do
    out="$(WHYCODE_FRAMES_DIR="$frames" cargo bench --bench detect_whycode -- \
        --warm-up-time 1 --measurement-time 3 'frames24' 2>/dev/null)"
    ours_full+=("$(criterion_ms detect/whycode/960x720/frames24/full <<<"$out")")
    ours_track+=("$(criterion_ms detect/whycode/960x720/frames24/track <<<"$out")")
    echo "round $round: ours ${ours_full[-1]} ms full, ${ours_track[-1]} ms tracking" >&2
    if [ -n "$driver" ]; then
        # shellcheck disable=SC2046 # scene.txt holds five numbers
        lines="$("$driver" $(cat "$frames/scene.txt") "$repeats" "$frames"/frame_*.pgm)"
        missed="$(awk '$4 < 1' <<<"$lines" | wc -l)"
        [ "$missed" -eq 0 ] || echo "round $round: the original's first search missed $missed frame(s)" >&2
        theirs_full+=("$(awk '{ s += $2 } END { printf "%.4f", s / NR }' <<<"$lines")")
        theirs_track+=("$(awk '$3 >= 0 { s += $3; n++ } END { printf "%.4f", s / n }' <<<"$lines")")
        echo "round $round: original ${theirs_full[-1]} ms full, ${theirs_track[-1]} ms tracking" >&2
    fi
done

of() { printf '%s\n' "$@" | median; }
full="$(of "${ours_full[@]}")"
track="$(of "${ours_track[@]}")"
if [ -n "$driver" ]; then
    ref_full="$(of "${theirs_full[@]}")"
    ref_track="$(of "${theirs_track[@]}")"
    source="the original on the same frames"
else
    ref_full=4.15
    ref_track=0.065
    source="issue 13's figures for the original (other frames)"
fi
echo "WhyCode, mean per frame over the 24 frames, median of $rounds rounds; reference: $source"
printf '| search | ours ms | original ms | original / ours |\n|---|---|---|---|\n'
awk -v a="$full" -v b="$ref_full" 'BEGIN { printf "| full | %.3f | %.3f | %.2f |\n", a, b, b / a }'
awk -v a="$track" -v b="$ref_track" 'BEGIN { printf "| tracking | %.4f | %.4f | %.2f |\n", a, b, b / a }'

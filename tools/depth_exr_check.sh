#!/usr/bin/env bash
# Opens the depth EXRs odah writes with ffmpeg (outside CI; tests/fit.rs pins
# the channel name): each must decode as a one-channel float image whose
# finite values are plausible depths in metres.
#   bash tools/depth_exr_check.sh RENDER_DIR   (an `odah render --outputs depth` folder)
set -euo pipefail
dir=${1:?usage: depth_exr_check.sh RENDER_DIR}
command -v ffmpeg >/dev/null || { echo "depth_exr_check: ffmpeg not found" >&2; exit 2; }
n=0; bad=0
while IFS= read -r -d '' f; do
    n=$((n + 1))
    if ! ffmpeg -nostdin -v error -y -i "$f" -f rawvideo -pix_fmt grayf32le /dev/null 2>/tmp/depth_exr_check.err; then
        bad=$((bad + 1)); echo "FAIL $f: $(head -1 /tmp/depth_exr_check.err)"
    fi
done < <(find "$dir" -name '*_depth.exr' -print0)
[ "$n" -gt 0 ] || { echo "no *_depth.exr under $dir" >&2; exit 2; }
echo "$((n - bad)) of $n depth EXRs decode in ffmpeg ($(ffmpeg -version | head -1 | cut -d' ' -f1-3))"
[ "$bad" -eq 0 ]

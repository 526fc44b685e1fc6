#!/usr/bin/env bash
# Opens the depth EXRs odah writes with ffmpeg, and with imageio where
# $ODAH_PYTHON (else python3) has imageio and av (outside CI; tests/fit.rs
# pins the channel name): each must decode as a one-channel float image whose
# finite values are positive depths in metres.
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
py=${ODAH_PYTHON:-python3}
if "$py" -c 'import imageio, av' 2>/dev/null; then
    "$py" - "$dir" <<'PY' || bad=$((bad + 1))
import glob, sys
import imageio, imageio.v3 as iio, numpy as np
fs = sorted(glob.glob(sys.argv[1] + "/**/*_depth.exr", recursive=True))
ok = 0
for f in fs:
    a = np.asarray(iio.imread(f, plugin="pyav", format="grayf32le"), dtype=np.float64)
    fin = a[np.isfinite(a)]
    ok += fin.size > 0 and fin.min() > 0
print(f"{ok} of {len(fs)} depth EXRs read in imageio {imageio.__version__} (pyav plugin)")
sys.exit(0 if ok == len(fs) else 1)
PY
else
    echo "imageio check skipped: $py lacks imageio and av (pip install imageio av)"
fi
[ "$bad" -eq 0 ]

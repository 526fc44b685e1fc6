#!/usr/bin/env bash
# Hostile inputs for odah (issue #26): builds each input in a fresh temp
# folder, runs odah on it under `/usr/bin/time -v`, `timeout` and an 8 GiB
# address-space cap, and prints a Markdown table: case | command | exit code |
# message | peak RSS MiB | seconds | files outside the dataset touched | notes.
#
#   bash tools/hostile_inputs.sh [ODAH_BINARY]     (default target/release/odah)
#
# Not part of CI: a developer's check, about 10-25 minutes on two cores.
# Environment:
#   HOSTILE_LOG      log folder (default /tmp/hostile-log): per case the full
#                    stderr and stdout, /usr/bin/time's report, the touched
#                    list; table.md holds the table
#   HOSTILE_TIMEOUT  seconds per odah run (default and most 120)
#   HOSTILE_ONLY     extended regex: run only the cases whose name matches
#
# The message column is the first stderr line that carries an error ("odah:
# error", a panic, a failed allocation), else stderr's first line (a pipeline
# prints its progress there), cut to 100 characters; stderr over 100 kB is
# prefixed with its size in bytes. "Files outside touched" lists what the run
# created (+), removed (-) or changed (~) anywhere under the case folder except
# its declared dataset/output folders (so the sentinel tree outside/, the
# inputs, the working directory cwd/ and TMPDIR tmp/ are all watched).
# Exit codes: 124 timeout, 134 abort (e.g. failed allocation),
# 137 killed, 139 segfault.
set -uo pipefail

BIN=${1:-target/release/odah}
if [[ ! -x $BIN ]]; then
    echo "hostile_inputs: no odah binary at $BIN (build it: cargo build --release)" >&2
    exit 2
fi
BIN=$(realpath "$BIN")
LOG=${HOSTILE_LOG:-/tmp/hostile-log}
LIMIT=${HOSTILE_TIMEOUT:-120}
if ! [[ $LIMIT =~ ^[0-9]+$ ]] || ((LIMIT < 1 || LIMIT > 120)); then
    LIMIT=120
fi
ONLY=${HOSTILE_ONLY:-}
MEM_KB=8388608 # 8 GiB of address space per odah run
for tool in python3 timeout prlimit /usr/bin/time find sha256sum flock; do
    command -v "$tool" >/dev/null || {
        echo "hostile_inputs: needs $tool" >&2
        exit 2
    }
done
mkdir -p "$LOG"
LOG=$(realpath "$LOG")
ROOT=$(mktemp -d "${TMPDIR:-/tmp}/odah-hostile.XXXXXX")
META=$ROOT/meta
mkdir -p "$META"
BG_PIDS=()

cleanup() {
    local p
    for p in "${BG_PIDS[@]}"; do
        kill -- "$p" 2>/dev/null
    done
    wait 2>/dev/null
    rm -rf "$ROOT"
}
trap cleanup EXIT
trap 'exit 130' INT TERM

say() { echo "hostile_inputs: $*" >&2; }

# ---------------------------------------------------------------- helpers

# bounded SECS CMD...: run CMD under the memory cap and a timeout.
bounded() {
    local secs=$1
    shift
    (
        ulimit -c 0
        ulimit -v "$MEM_KB"
        exec timeout -k 5 "$secs" "$@"
    ) </dev/null
}

cat >"$ROOT/gen.py" <<'PY'
"""Builders and checks for tools/hostile_inputs.sh (no numpy needed)."""
import array, json, math, os, re, struct, sys, zipfile

def npy_header(descr, shape):
    d = "{'descr': '%s', 'fortran_order': False, 'shape': %s, }" % (descr, repr(tuple(shape)))
    d += ' ' * (63 - (10 + len(d)) % 64) + '\n'
    return b'\x93NUMPY\x01\x00' + struct.pack('<H', len(d)) + d.encode()

def npy(shape, values=None):
    n = math.prod(shape)
    a = array.array('d', values if values is not None else [0.0] * n)
    return npy_header('<f8', shape) + a.tobytes()

def write_zeros(z, name, shape):
    with z.open(name, 'w', force_zip64=True) as f:
        f.write(npy_header('<f8', shape))
        left = math.prod(shape) * 8
        chunk = bytes(64 << 20)
        while left:
            k = min(left, len(chunk))
            f.write(chunk if k == len(chunk) else chunk[:k])
            left -= k

def npz_bomb(out, kind):
    # A deflated entry declaring ~3e9 bytes of float64 zeros (a few MB on disk).
    with zipfile.ZipFile(out, 'w', zipfile.ZIP_DEFLATED, compresslevel=9) as z:
        if kind == 'model':
            write_zeros(z, 'v_template.npy', (125_000_000, 3))
        else:
            f = 5_208_333  # poses [F,24,3] f64 = 3.0e9 bytes
            z.writestr('betas.npy', npy((13,)))
            write_zeros(z, 'poses.npy', (f, 24, 3))
            write_zeros(z, 'transl.npy', (f, 3))

def npz_many(out, base, n):
    with zipfile.ZipFile(base) as b, zipfile.ZipFile(out, 'w', zipfile.ZIP_STORED) as z:
        for i in b.infolist():
            z.writestr(i.filename, b.read(i))
        small = npy((1,))
        for k in range(int(n)):
            z.writestr('extra%06d.npy' % k, small)

def trc_header(markers, frames):
    names = '\t'.join('M%d\t\t' % (i + 1) for i in range(markers))
    xyz = '\t'.join('X%d\tY%d\tZ%d' % (i + 1, i + 1, i + 1) for i in range(markers))
    return ('PathFileType\t4\t(X/Y/Z)\thostile.trc\n'
            'DataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits\tOrigDataRate\tOrigDataStartFrame\tOrigNumFrames\n'
            '240\t240\t%d\t%d\tmm\t240\t1\t%d\n'
            'Frame#\tTime\t%s\n\t\t%s\n\n') % (frames, markers, frames, names, xyz)

def trc_short_rows(out, markers, rows):
    markers, rows = int(markers), int(rows)
    with open(out, 'w') as f:
        f.write(trc_header(markers, rows))
        for i in range(rows):
            f.write('%d\t%.6f\n' % (i + 1, i / 240))

def trc_wide(out, markers, rows):
    markers, rows = int(markers), int(rows)
    with open(out, 'w') as f:
        f.write(trc_header(markers, rows))
        for i in range(rows):
            vals = '\t'.join('%d.0\t%d.5\t1000.0' % (m % 997, i) for m in range(markers))
            f.write('%d\t%.6f\t%s\n' % (i + 1, i / 240, vals))

def trc_lines(path):
    with open(path) as f:
        return f.read().split('\n')

def trc_edit(src, out, mode):
    """empty: header, no rows; blank: every marker field blank; nan: every
    marker field 'NaN'; hole: the middle row's marker fields blank."""
    lines = trc_lines(src)
    head, rows = lines[:6], [l for l in lines[6:] if l.strip()]
    vals = head[2].split('\t')
    if mode == 'empty':
        vals[2] = vals[7] = '0'
        head[2] = '\t'.join(vals)
        rows = []
    else:
        pick = range(len(rows)) if mode in ('blank', 'nan') else [len(rows) // 2]
        fill = 'NaN' if mode == 'nan' else ''
        for r in pick:
            f = rows[r].split('\t')
            rows[r] = '\t'.join(f[:2] + [fill] * (len(f) - 2))
    with open(out, 'w') as f:
        f.write('\n'.join(head + rows) + '\n')

def params_json(out, frames, what='', value='0'):
    frames = int(frames)
    v = float(value)
    betas = [0.0] * 13
    pose = [[0.0, 0.0, 0.0] for _ in range(24)]
    if what == 'axis':
        pose[1] = [v, 0.0, 0.0]
    if what == 'betas':
        betas[0] = v
    tr = [0.0, 0.0, v if what == 'transl' else 0.0]
    with open(out, 'w') as f:
        f.write('{"betas": %s, "poses": [' % json.dumps(betas))
        p = json.dumps(pose)
        for k in range(frames):
            f.write(('' if k == 0 else ',') + p)
        f.write('], "transl": [')
        t = json.dumps(tr)
        for k in range(frames):
            f.write(('' if k == 0 else ',') + t)
        f.write(']}')

def plan_edit(path, job, field, value):
    p = json.load(open(path))
    for j in p['jobs']:
        if j['id'] == job:
            j[field] = json.loads(value)
    if field == 'frames':
        p['subjects'][0]['frames'] += 1
    json.dump(p, open(path, 'w'), indent=2)

def fit_edit(path, field):
    d = json.load(open(path))
    t = d['trials'][0]
    if field == 'transl':
        t['transl'][0] = [1e308, 1e308, 1e308]
    else:
        t['poses'][0][0] = [1e308, 0.0, 0.0]
    json.dump(d, open(path, 'w'), indent=1)

def xml_scale(path, model, scale, motion):
    s = open(path).read()
    s = s.replace('</ModelScaler>', '<output_model_file>%s</output_model_file>'
                  '<output_scale_file>%s</output_scale_file></ModelScaler>' % (model, scale), 1)
    s = re.sub(r'<output_model_file>[^<]*</output_model_file>(\s*<max_marker)',
               '<output_model_file>%s</output_model_file><output_motion_file>%s</output_motion_file>\\1'
               % (model, motion), s, count=1)
    open(path, 'w').write(s)

def xml_ik(path, resdir, motion):
    s = open(path).read()
    s = s.replace('</InverseKinematicsTool>',
                  '<results_directory>%s</results_directory><report_marker_locations>true'
                  '</report_marker_locations><report_errors>true</report_errors>'
                  '<output_motion_file>%s</output_motion_file></InverseKinematicsTool>' % (resdir, motion), 1)
    open(path, 'w').write(s)

def rename_subject(study, old, new):
    d = os.path.join(study, new)
    for n in os.listdir(d):
        if n.startswith(old + '_'):
            os.rename(os.path.join(d, n), os.path.join(d, new + n[len(old):]))
    p = os.path.join(d, new + '_scale_setup.xml')
    s = open(p).read().replace('<marker_file>%s_static.trc' % old, '<marker_file>%s_static.trc' % new)
    open(p, 'w').write(s)

def big_line(out, mode, mb):
    n = int(float(mb) * 1e6)
    with open(out, 'w') as f:
        if mode == 'dir':
            f.write('[study]\ndir = "')
        else:
            f.write('[study.synthetic]\nskaters = 1\nbogus = ')
        chunk = 'a' * (1 << 20)
        left = n
        while left:
            k = min(left, len(chunk))
            f.write(chunk[:k])
            left -= k
        f.write('"\n' if mode == 'dir' else '\n')

def nonfinite_npy(b):
    if b[:6] != b'\x93NUMPY':
        return None
    hl = struct.unpack('<H', b[8:10])[0] if b[6] == 1 else struct.unpack('<I', b[8:12])[0]
    start = 10 if b[6] == 1 else 12
    h = b[start:start + hl].decode('latin1')
    m = re.search(r"'descr':\s*'([<|]?)([fiub])(\d)'", h)
    if not m or m.group(2) != 'f':
        return 0
    code = {'4': 'f', '8': 'd'}.get(m.group(3))
    if code is None:
        return 0
    body = b[start + hl:]
    body = body[:len(body) - len(body) % array.array(code).itemsize]
    a = array.array(code)
    a.frombytes(body[:400_000_000])
    return sum(1 for x in a if not math.isfinite(x))

def nancheck(*paths):
    """Counts NaN/Inf/null in text outputs and non-finite floats in .npy/.npz."""
    hits, scanned = [], 0
    files = []
    for p in paths:
        if os.path.isdir(p):
            for r, _, fs in os.walk(p):
                files += [os.path.join(r, f) for f in fs]
        elif os.path.isfile(p):
            files.append(p)
    word = re.compile(rb'(?i)\b(nan|null|[-+]?inf(inity)?)\b')
    for f in sorted(files):
        if os.path.basename(f).startswith('.') or os.path.getsize(f) > 2_000_000_000:
            continue
        ext = os.path.splitext(f)[1].lower()
        try:
            b = open(f, 'rb').read()
        except OSError:
            continue
        n = 0
        if ext == '.npy':
            n = nonfinite_npy(b) or 0
        elif ext == '.npz':
            try:
                with zipfile.ZipFile(f) as z:
                    n = sum(nonfinite_npy(z.read(i)) or 0 for i in z.namelist())
            except Exception:
                n = 0
        elif ext in ('.png', '.exr', '.mp4'):
            continue
        else:
            n = len(word.findall(b))
        scanned += 1
        if n:
            hits.append('%s (%d)' % (os.path.basename(f), n))
    if not scanned:
        print('no outputs')
    elif hits:
        print('NaN/Inf/null in ' + ', '.join(hits[:6]) + (' +%d more' % (len(hits) - 6) if len(hits) > 6 else ''))
    else:
        print('%d outputs, no NaN/Inf/null' % scanned)

def json_keys(path):
    try:
        d = json.load(open(path))
        print(','.join(sorted(d)[:6]) if isinstance(d, dict) else type(d).__name__)
    except Exception as e:
        print('unreadable (%s)' % type(e).__name__)

if __name__ == '__main__':
    globals()[sys.argv[1]](*sys.argv[2:])
PY
gen() { python3 "$ROOT/gen.py" "$@"; }

# The case folder $T: outside/ (the sentinel tree), cwd/ (the working
# directory of every run), in/ (inputs). DATASETS: folders the run may write.
new_case() {
    CASE=$1
    T=$ROOT/c-$1
    DATASETS=()
    NOTE=""
    SKIP=""
    DISPLAY=""
    mkdir -p "$T/outside/sub" "$T/outside/victim/deep" "$T/cwd" "$T/in" "$T/tmp"
    echo keep >"$T/outside/a.txt"
    head -c 4096 /dev/urandom >"$T/outside/b.bin"
    echo keep >"$T/outside/sub/c.txt"
    echo victim >"$T/outside/victim/v1.txt"
    echo victim >"$T/outside/victim/deep/v2.txt"
}

# sentinel PATH...: files an attack targets, made beforehand so a write shows.
sentinel() {
    local p
    for p; do
        mkdir -p "$(dirname "$p")"
        echo "sentinel $p" >"$p"
    done
}

want() { [[ -z $ONLY || $1 =~ $ONLY ]]; }

snap() {
    local prune=() d
    for d in "${DATASETS[@]}"; do
        prune+=(-path "$d" -prune -o)
    done
    find "$T" -mindepth 1 "${prune[@]}" -printf '%P\t%s\t%T@\t%y\n' 2>/dev/null | sort
}

outside_sha() { find "$T/outside" -printf '%p %s %T@\n' | sort | sha256sum | cut -c1-16; }

# touched BEFORE AFTER: +new -removed ~changed paths, or "none".
touched() {
    awk -F'\t' 'NR == FNR { b[$1] = $0; next }
        { a[$1] = $0 }
        END {
            for (k in a) if (!(k in b)) print "+" k; else if (a[k] != b[k]) print "~" k
            for (k in b) if (!(k in a)) print "-" k
        }' "$1" "$2" | sort -k1.2
}

esc() { # one table cell: no pipes, newlines or control characters
    local s=$1
    s=${s//$'\r'/}
    s=${s//$'\n'/ }
    s=${s//|/\\|}
    printf '%s' "$s"
}

short() { # a command line for the table
    local s=$*
    s=${s//"$BIN"/odah}
    s=${s//"$T"/\$T}
    printf '%s' "$s"
}

rc_label() {
    case $1 in
    124) echo "124 (timeout)" ;;
    134) echo "134 (SIGABRT)" ;;
    137) echo "137 (SIGKILL)" ;;
    139) echo "139 (SIGSEGV)" ;;
    *) echo "$1" ;;
    esac
}

message() { # first error line of stderr (else its first line)
    local err=$1 line size
    line=$(grep -m1 -a -E 'odah: error|panicked|memory allocation|^error|Error:' "$err" | cut -c1-300)
    [[ -n $line ]] || line=$(head -n1 "$err" | cut -c1-300)
    line=$(printf '%s' "$line" | tr -d '\000-\010\013-\037')
    size=$(stat -c %s "$err")
    if ((size > 100000)); then
        line="[stderr $size B] $line"
    fi
    [[ -n $line ]] || line="(no stderr)"
    printf '%s' "$line"
}

TABLE=$LOG/table.md
row() { printf '%s\n' "$1" | tee -a "$TABLE"; }

# measure DISPLAY CMD...: the case's odah run, bounded, timed, watched.
measure() {
    DISPLAY=$(short "$1")
    shift
    local tf=$META/$CASE.time
    snap >"$META/$CASE.before"
    SHA_BEFORE=$(outside_sha)
    say "$CASE: $DISPLAY"
    (
        cd "$T/cwd" || exit 1
        export TMPDIR=$T/tmp
        ulimit -c 0
        ulimit -v "$MEM_KB"
        exec /usr/bin/time -v -o "$tf" timeout -k 5 "$LIMIT" "$@"
    ) </dev/null >"$LOG/$CASE.stdout" 2>"$LOG/$CASE.stderr"
    RC=$?
    snap >"$META/$CASE.after"
    SHA_AFTER=$(outside_sha)
    cp "$tf" "$LOG/$CASE.time" 2>/dev/null
    RSS=$(awk '/Maximum resident set size/ { printf "%.0f", $NF / 1024 }' "$tf" 2>/dev/null)
    SECS=$(awk '/Elapsed \(wall clock\)/ { n = split($NF, a, ":"); s = 0
        for (i = 1; i <= n; i++) s = s * 60 + a[i]; printf "%.1f", s }' "$tf" 2>/dev/null)
    touched "$META/$CASE.before" "$META/$CASE.after" >"$LOG/$CASE.touched"
    {
        echo "outside sha before $SHA_BEFORE after $SHA_AFTER"
        echo "exit $RC"
    } >>"$LOG/$CASE.touched"
}

emit() {
    local t msg n nan_line
    if [[ -n $SKIP ]]; then
        row "| $CASE | $(esc "${DISPLAY:-}") | - | $(esc "skipped: $SKIP") | - | - | - | $(esc "$NOTE") |"
        rm -rf "$T"
        return
    fi
    # A NaN the program itself reports (a summary line) goes to the notes.
    nan_line=$(grep -m1 -a -w -i 'nan' "$LOG/$CASE.stderr" | cut -c1-90)
    [[ -n $nan_line ]] && note "stderr: $nan_line"
    msg=$(short "$(message "$LOG/$CASE.stderr")")
    msg=${msg:0:100}
    t=$(grep -v -e '^outside sha' -e '^exit ' "$LOG/$CASE.touched" | head -n 4 | paste -sd ' ' -)
    n=$(grep -c -v -e '^outside sha' -e '^exit ' "$LOG/$CASE.touched")
    ((n > 4)) && t="$t (+$((n - 4)) more)"
    [[ -n $t ]] || t=none
    row "| $CASE | \`$(esc "$DISPLAY")\` | $(rc_label "$RC") | $(esc "$msg") | ${RSS:-?} | ${SECS:-?} | $(esc "$t") | $(esc "$(short "$NOTE")") |"
    rm -rf "$T" # this case's inputs and outputs: the disk stays small
}

note() { NOTE="${NOTE:+$NOTE; }$*"; }

# ------------------------------------------------------ configurations

# rest_tables W H TWO_VIEW: everything but [study] of the tiny study.
rest_tables() {
    cat <<EOF

[stage3]
setups = [1]
outputs = ["png"]
frames = [0, 4]
msaa = 1
two_view = $3

[cameras]
width = $1
height = $2

[baseline]
noise_px = [0.0]
EOF
}

synth_table() {
    cat <<EOF
# tools/hostile_inputs.sh: one skater, two short trials, tiny images.
[study.synthetic]
skaters = 1
trials = 2
bad_trials = 0
length = 4.0
seed = $1
EOF
}

tiny_config() { synth_table 1 && rest_tables "${1:-64}" "${2:-36}" false; }

study_config() { printf '[study]\ndir = "%s"\n' "$1" && rest_tables 64 36 "${2:-false}"; }

# ---------------------------------------------------------- base data

BASE=$ROOT/base
mkdir -p "$BASE"
: >"$TABLE"
tiny_config >"$BASE/tiny.toml"
{ synth_table 2 && rest_tables 64 36 false; } >"$BASE/other.toml"
say "setup: base datasets in $BASE (log $LOG/setup.log)"
{
    bounded 120 "$BIN" pipeline "$BASE/tiny.toml" --out "$BASE/ds" &&
        bounded 120 "$BIN" pipeline "$BASE/tiny.toml" --out "$BASE/sh1" --shard 1/2 &&
        bounded 120 "$BIN" pipeline "$BASE/tiny.toml" --out "$BASE/sh2" --shard 2/2 &&
        bounded 120 "$BIN" pipeline "$BASE/other.toml" --out "$BASE/other" &&
        bounded 120 "$BIN" body export --out "$BASE/body.npz"
} >"$LOG/setup.log" 2>&1
BASE_RC=$?
if ((BASE_RC != 0)); then
    say "setup failed ($BASE_RC); cases that need the base data are skipped"
fi
TRIAL=T01_normal_locked
base_ok() {
    if ((BASE_RC != 0)); then
        SKIP="base setup failed (see setup.log)"
        return 1
    fi
}

echo
row "odah: $BIN ($("$BIN" --version 2>/dev/null)); timeout ${LIMIT} s, address space 8 GiB; $(date -u +%Y-%m-%dT%H:%MZ)"
row ""
row "| case | command | exit code | message | peak RSS MiB | seconds | files outside touched | notes |"
row "|---|---|---|---|---|---|---|---|"

# ------------------------------------------------ 1: plan.json escapes

plan_case() { # NAME JOB FIELD JSON-VALUE
    new_case "$1"
    base_ok || {
        emit
        return
    }
    cp -a "$BASE/ds" "$T/ds"
    cp "$BASE/tiny.toml" "$T/in/tiny.toml"
    # The job log of id ../../outside/x goes to $T/outside/x.json. No file
    # at y.json: the absolute id's marker is read from there first.
    sentinel "$T/outside/x.json"
    gen plan_edit "$T/ds/.odah/plan.json" "$2" "$3" "$4"
    rm -f "$T/ds/.odah/jobs/$2.json"
    DATASETS=("$T/ds")
    measure "odah pipeline \$T/in/tiny.toml --out \$T/ds   # plan.json: job $2 $3 = $4" \
        "$BIN" pipeline "$T/in/tiny.toml" --out "$T/ds"
    emit
}
want 1a-owns-absolute && plan_case 1a-owns-absolute report owns "[\"$ROOT/c-1a-owns-absolute/outside/victim\"]"
want 1b-owns-dotdot && plan_case 1b-owns-dotdot report owns '["../outside/victim"]'
want 1c-id-dotdot && plan_case 1c-id-dotdot report id '"../../outside/x"'
want 1d-id-absolute && plan_case 1d-id-absolute report id "\"$ROOT/c-1d-id-absolute/outside/y\""

# --------------------------------------- 2: setups that name outputs

setup_case() { # NAME MODE(study|outside)
    new_case "$1"
    base_ok || {
        emit
        return
    }
    cp -a "$BASE/ds/input" "$T/study"
    local s=$T/study/P1/P1_scale_setup.xml
    if [[ $2 == study ]]; then
        gen xml_scale "$s" ../generic_skater.osim ../ik_setup.xml P1_static.trc
        gen xml_ik "$T/study/ik_setup.xml" . "P1/$TRIAL.trc"
    else
        sentinel "$T/outside/victim.osim" "$T/outside/victim.mot" "$T/outside/victim_scale.xml" \
            "$T/outside/victim_ik.mot"
        gen xml_scale "$s" "$T/outside/victim.osim" "$T/outside/victim_scale.xml" "$T/outside/victim.mot"
        gen xml_ik "$T/study/ik_setup.xml" "$T/outside" "$T/outside/victim_ik.mot"
    fi
    study_config ../study >"$T/in/study.toml"
    DATASETS=("$T/ds")
    measure "odah pipeline \$T/in/study.toml --out \$T/ds   # setups' outputs -> $2" \
        "$BIN" pipeline "$T/in/study.toml" --out "$T/ds"
    emit
}
want 2a-setup-outputs-into-study && setup_case 2a-setup-outputs-into-study study
want 2b-setup-outputs-outside && setup_case 2b-setup-outputs-outside outside

# ------------------------------------------------------------ 3: merge

merge_shards() { # copies of the two shards into $T
    cp -a "$BASE/sh1" "$T/sh1"
    cp -a "$BASE/sh2" "$T/sh2"
}

if want 3a-merge-into-live-run; then
    new_case 3a-merge-into-live-run
    if base_ok; then
        merge_shards
        cp "$BASE/tiny.toml" "$T/in/tiny.toml"
        (
            cd "$T/cwd" || exit 1
            ulimit -c 0
            ulimit -v "$MEM_KB"
            exec timeout -k 5 "$LIMIT" "$BIN" pipeline "$T/in/tiny.toml" --out "$T/live"
        ) </dev/null >"$LOG/$CASE.live.log" 2>&1 &
        live=$!
        BG_PIDS+=("$live")
        for _ in $(seq 200); do
            [[ -f $T/live/.odah/config.toml ]] && ! flock -n "$T/live/.odah/lock" true 2>/dev/null && break
            sleep 0.1
        done
        if flock -n "$T/live/.odah/lock" true 2>/dev/null; then
            note "live run did not hold its lock when merge started"
        fi
        DATASETS=("$T/live")
        measure "odah merge \$T/sh1 \$T/sh2 --out \$T/live   # while 'odah pipeline --out \$T/live' runs" \
            "$BIN" merge "$T/sh1" "$T/sh2" --out "$T/live"
        wait "$live"
        note "live run exit $?: $(grep -m1 -a 'odah: error' "$LOG/$CASE.live.log" | cut -c1-120)"
        bounded 60 "$BIN" verify "$T/live" >"$LOG/$CASE.verify" 2>&1
        note "verify \$T/live exit $? ($(tail -n1 "$LOG/$CASE.verify" | cut -c1-80))"
    fi
    emit
fi

if want 3b-merge-onto-a-shard; then
    new_case 3b-merge-onto-a-shard
    if base_ok; then
        merge_shards
        DATASETS=("$T/sh1")
        measure "odah merge \$T/sh1 \$T/sh2 --out \$T/sh1" "$BIN" merge "$T/sh1" "$T/sh2" --out "$T/sh1"
        bounded 60 "$BIN" verify "$T/sh1" >"$LOG/$CASE.verify" 2>&1
        note "verify \$T/sh1 exit $? ($(tail -n1 "$LOG/$CASE.verify" | cut -c1-80))"
        note "sh1 manifest shard: $(python3 -c 'import json,sys; print(json.load(open(sys.argv[1])).get("shard"))' "$T/sh1/manifest.json" 2>&1 | head -c 60)"
    fi
    emit
fi

merge_other() { # NAME KIND(config|plan): merge into a complete dataset of another config/plan
    new_case "$1"
    base_ok || {
        emit
        return
    }
    merge_shards
    if [[ $2 == config ]]; then
        cp -a "$BASE/other" "$T/other"
    else
        cp -a "$BASE/ds" "$T/other"
        gen plan_edit "$T/other/.odah/plan.json" none frames 0
    fi
    # $T/other is not declared a dataset: a merge that writes into it shows.
    measure "odah merge \$T/sh1 \$T/sh2 --out \$T/other   # other = complete dataset of another $2" \
        "$BIN" merge "$T/sh1" "$T/sh2" --out "$T/other"
    bounded 60 "$BIN" verify "$T/other" >"$LOG/$CASE.verify" 2>&1
    note "verify \$T/other exit $?"
    emit
}
want 3c-merge-into-other-config && merge_other 3c-merge-into-other-config config
want 3d-merge-into-other-plan && merge_other 3d-merge-into-other-plan plan

# ----------------------------------------------------------- 4: memory

if want 4a-npz-bomb-as-model; then
    new_case 4a-npz-bomb-as-model
    gen npz_bomb "$T/in/bomb.npz" model
    gen params_json "$T/in/p.json" 1
    note "bomb.npz $(stat -c %s "$T/in/bomb.npz") B, v_template declares 3.0e9 B"
    mkdir -p "$T/out"
    DATASETS=("$T/out")
    measure "odah body pose --model \$T/in/bomb.npz --params \$T/in/p.json --out \$T/out/v.npy" \
        "$BIN" body pose --model "$T/in/bomb.npz" --params "$T/in/p.json" --out "$T/out/v.npy"
    emit
fi

if want 4a-npz-bomb-as-params; then
    new_case 4a-npz-bomb-as-params
    gen npz_bomb "$T/in/bomb.npz" params
    note "bomb.npz $(stat -c %s "$T/in/bomb.npz") B, poses declares 3.0e9 B"
    mkdir -p "$T/out"
    DATASETS=("$T/out")
    measure "odah body pose --model default --params \$T/in/bomb.npz --out \$T/out/v.npy" \
        "$BIN" body pose --model default --params "$T/in/bomb.npz" --out "$T/out/v.npy"
    emit
fi

if want 4b-npz-100k-entries-model; then
    new_case 4b-npz-100k-entries-model
    if base_ok; then
        gen npz_many "$T/in/many.npz" "$BASE/body.npz" 100000
        gen params_json "$T/in/p.json" 1
        mkdir -p "$T/out"
        DATASETS=("$T/out")
        measure "odah body pose --model \$T/in/many.npz --params \$T/in/p.json --out \$T/out/v.npy   # body + 100,000 entries" \
            "$BIN" body pose --model "$T/in/many.npz" --params "$T/in/p.json" --out "$T/out/v.npy"
    fi
    emit
fi

if want 4b-npz-100k-entries-params; then
    new_case 4b-npz-100k-entries-params
    if base_ok; then
        gen npz_many "$T/in/many.npz" "$BASE/ds/stage2/P1/$TRIAL.npz" 100000
        mkdir -p "$T/out"
        DATASETS=("$T/out")
        measure "odah body pose --model default --params \$T/in/many.npz --out \$T/out/v.npy   # fit npz + 100,000 entries" \
            "$BIN" body pose --model default --params "$T/in/many.npz" --out "$T/out/v.npy"
    fi
    emit
fi

if want 4c-trc-30k-markers-short-rows; then
    new_case 4c-trc-30k-markers-short-rows
    gen trc_short_rows "$T/in/big.trc" 30000 200000
    note "big.trc $(stat -c %s "$T/in/big.trc") B"
    mkdir -p "$T/out"
    DATASETS=("$T/out")
    measure "odah clean --trc \$T/in/big.trc --out \$T/out/c.trc   # 30,000 markers, 200,000 rows 'i<TAB>t'" \
        "$BIN" clean --trc "$T/in/big.trc" --out "$T/out/c.trc"
    emit
fi

if want 4d-pose-100k-frames; then
    new_case 4d-pose-100k-frames
    gen params_json "$T/in/p.json" 100000
    note "p.json $(stat -c %s "$T/in/p.json") B"
    mkdir -p "$T/out"
    DATASETS=("$T/out")
    measure "odah body pose --model default --params \$T/in/p.json --out \$T/out/v.npy   # 100,000 frames" \
        "$BIN" body pose --model default --params "$T/in/p.json" --out "$T/out/v.npy"
    note "v.npy: $(stat -c %s "$T/out/v.npy" 2>/dev/null || echo none) B"
    emit
fi

synth_case() { # NAME FLAG VALUE
    new_case "$1"
    DATASETS=("$T/study")
    measure "odah synth --skaters 1 --trials 1 --bad 0 $2 $3 --out \$T/study" \
        "$BIN" synth --skaters 1 --trials 1 --bad 0 "$2" "$3" --out "$T/study"
    if [[ -d $T/study ]]; then
        note "study: $(du -sb "$T/study" | cut -f1) B"
    fi
    emit
}
want 4e-synth-length-1e9 && synth_case 4e-synth-length-1e9 --length 1e9
want 4e-synth-rate-1e9 && synth_case 4e-synth-rate-1e9 --rate 1e9

bench_case() { # NAME ARGS...
    new_case "$1"
    shift
    measure "odah bench $*" "$BIN" bench "$@"
    emit
}
want 4f-bench-lbs && bench_case 4f-bench-lbs lbs --frames 100000000 --reps 1
want 4f-bench-fk && bench_case 4f-bench-fk fk --frames 100000000 --reps 1
want 4f-bench-render && bench_case 4f-bench-render render --frames 100000000 --width 64 --height 36 --blender-frames 0
want 4f-bench-fit && bench_case 4f-bench-fit fit --frames 100000000

# ---------------------------------------------------- 5: work that explodes

if want 5a-trc-100k-markers; then
    new_case 5a-trc-100k-markers
    gen trc_wide "$T/in/wide.trc" 100000 3
    note "wide.trc $(stat -c %s "$T/in/wide.trc") B"
    mkdir -p "$T/out"
    DATASETS=("$T/out")
    measure "odah clean --trc \$T/in/wide.trc --out \$T/out/c.trc   # 100,000 distinct markers, 3 rows" \
        "$BIN" clean --trc "$T/in/wide.trc" --out "$T/out/c.trc"
    emit
fi

eval_loop() { # NAME LINKS
    new_case "$1"
    base_ok || {
        emit
        return
    }
    mkdir -p "$T/pred/setup1" "$T/truth/P1"
    cp "$BASE/ds/stage1/P1/ik/"*.mot "$T/truth/P1/"
    cp "$BASE/ds/stage4/baseline/P1/setup1/noise0px/"*.mot "$T/pred/setup1/"
    local k
    for ((k = 1; k <= $2; k++)); do
        ln -s . "$T/pred/setup1/loop$k"
    done
    DATASETS=("$T/eval")
    measure "odah eval --pred \$T/pred --truth \$T/truth --out \$T/eval   # $2 x 'ln -s . loop'" \
        "$BIN" eval --pred "$T/pred" --truth "$T/truth" --out "$T/eval"
    if [[ -f $T/eval/mae_trials.csv ]]; then
        note "$(find "$T/pred/setup1" -maxdepth 1 -name '*.mot' | wc -l) predictions; mae_trials.csv has $(($(wc -l <"$T/eval/mae_trials.csv") - 1)) rows"
    fi
    emit
}
want 5b-eval-1-symlink-loop && eval_loop 5b-eval-1-symlink-loop 1
want 5b-eval-3-symlink-loops && eval_loop 5b-eval-3-symlink-loops 3

# ----------------------------------------------------- 6: non-finite output

pose_case() { # NAME WHAT VALUE
    new_case "$1"
    gen params_json "$T/in/p.json" 1 "$2" "$3"
    mkdir -p "$T/out"
    DATASETS=("$T/out")
    measure "odah body pose --model default --params \$T/in/p.json --out \$T/out/v.npy --joints-out \$T/out/j.npy   # $2 = $3" \
        "$BIN" body pose --model default --params "$T/in/p.json" --out "$T/out/v.npy" --joints-out "$T/out/j.npy"
    note "$(gen nancheck "$T/out")"
    emit
}
want 6a-pose-axis-1e200 && pose_case 6a-pose-axis-1e200 axis 1e200
want 6a-pose-betas-1e308 && pose_case 6a-pose-betas-1e308 betas 1e308
want 6a-pose-transl-1e308 && pose_case 6a-pose-transl-1e308 transl 1e308

cameras_case() { # NAME FIELD
    new_case "$1"
    base_ok || {
        emit
        return
    }
    cp -a "$BASE/ds" "$T/ds"
    gen fit_edit "$T/ds/stage2/P1/fit.json" "$2"
    DATASETS=("$T/cam")
    measure "odah cameras --fit \$T/ds/stage2/P1 --setup 1 --out \$T/cam   # fit.json: $2[0] = 1e308" \
        "$BIN" cameras --fit "$T/ds/stage2/P1" --setup 1 --out "$T/cam"
    note "$(gen nancheck "$T/cam")"
    emit
}
want 6b-cameras-transl-1e308 && cameras_case 6b-cameras-transl-1e308 transl
want 6b-cameras-poses-1e308 && cameras_case 6b-cameras-poses-1e308 poses

scale_case() { # NAME MODE(empty|blank|nan)
    new_case "$1"
    base_ok || {
        emit
        return
    }
    cp -a "$BASE/ds/input" "$T/in/study"
    gen trc_edit "$T/in/study/P1/P1_static.trc" "$T/in/static.trc" "$2"
    mkdir -p "$T/out"
    DATASETS=("$T/out")
    measure "odah scale --setup \$T/in/study/P1/P1_scale_setup.xml --static \$T/in/static.trc --out \$T/out/s.osim ...   # static: $2" \
        "$BIN" scale --setup "$T/in/study/P1/P1_scale_setup.xml" --static "$T/in/static.trc" \
        --out "$T/out/s.osim" --scale-file "$T/out/scale_set.xml" --static-pose "$T/out/static.mot"
    note "$(gen nancheck "$T/out")"
    emit
}
want 6c-scale-empty-static && scale_case 6c-scale-empty-static empty
want 6c-scale-all-missing-static && scale_case 6c-scale-all-missing-static blank
want 6c-scale-all-NaN-static && scale_case 6c-scale-all-NaN-static nan

if want 6d-ik-one-missing-frame; then
    new_case 6d-ik-one-missing-frame
    if base_ok; then
        cp "$BASE/ds/input/ik_setup.xml" "$T/in/ik_setup.xml"
        cp "$BASE/ds/stage1/P1/model/P1_scaled.osim" "$T/in/"
        gen trc_edit "$BASE/ds/stage1/P1/clean/$TRIAL.trc" "$T/in/hole.trc" hole
        mkdir -p "$T/out"
        DATASETS=("$T/out")
        measure "odah ik --setup \$T/in/ik_setup.xml --model \$T/in/P1_scaled.osim --trc \$T/in/hole.trc --out \$T/out/m.mot ...   # middle frame all missing" \
            "$BIN" ik --setup "$T/in/ik_setup.xml" --model "$T/in/P1_scaled.osim" --trc "$T/in/hole.trc" \
            --out "$T/out/m.mot" --errors "$T/out/m_err.sto" --report "$T/out/r.json"
        note "$(gen nancheck "$T/out")"
    fi
    emit
fi

# ------------------------------------------------------------ 7: messages

big_config_case() { # NAME MODE
    new_case "$1"
    gen big_line "$T/in/big.toml" "$2" 200
    DATASETS=("$T/ds")
    measure "odah pipeline \$T/in/big.toml --out \$T/ds   # 200 MB line ($2)" \
        "$BIN" pipeline "$T/in/big.toml" --out "$T/ds"
    note "stderr $(stat -c %s "$LOG/$CASE.stderr") B"
    emit
}
want 7a-toml-200MB-dir && big_config_case 7a-toml-200MB-dir dir
want 7a-toml-200MB-value && big_config_case 7a-toml-200MB-value value

size_case() { # NAME W H
    new_case "$1"
    tiny_config "$2" "$3" >"$T/in/size.toml"
    DATASETS=("$T/ds")
    measure "odah pipeline \$T/in/size.toml --out \$T/ds   # [cameras] width = $2, height = $3" \
        "$BIN" pipeline "$T/in/size.toml" --out "$T/ds"
    emit
}
want 7b-image-4e9-by-4e9 && size_case 7b-image-4e9-by-4e9 4000000000 4000000000
want 7b-image-100k-by-100k && size_case 7b-image-100k-by-100k 100000 100000

if want 7c-trial-named-systematic; then
    new_case 7c-trial-named-systematic
    if base_ok; then
        cp -a "$BASE/ds/input" "$T/study"
        mv "$T/study/P1/$TRIAL.trc" "$T/study/P1/systematic.trc"
        study_config ../study >"$T/in/study.toml"
        DATASETS=("$T/ds")
        measure "odah pipeline \$T/in/study.toml --out \$T/ds   # study trial P1/systematic.trc" \
            "$BIN" pipeline "$T/in/study.toml" --out "$T/ds"
        note "clean/systematic.json keys: $(gen json_keys "$T/ds/stage1/P1/clean/systematic.json")"
        note "clean/ files: $(find "$T/ds/stage1/P1/clean" -maxdepth 1 -type f -printf '%f ' 2>/dev/null)"
        bounded 60 "$BIN" verify "$T/ds" >"$LOG/$CASE.verify" 2>&1
        note "verify exit $?"
    fi
    emit
fi

if want 7d-two-view-P1-and-P1_retest; then
    new_case 7d-two-view-P1-and-P1_retest
    if ! command -v ffmpeg >/dev/null; then
        SKIP="no ffmpeg"
    elif base_ok; then
        cp -a "$BASE/ds/input" "$T/study"
        cp -a "$T/study/P1" "$T/study/P1_retest"
        gen rename_subject "$T/study" P1 P1_retest
        study_config ../study true >"$T/in/study.toml"
        DATASETS=("$T/ds")
        measure "odah pipeline \$T/in/study.toml --out \$T/ds   # subjects P1, P1_retest; two_view = true" \
            "$BIN" pipeline "$T/in/study.toml" --out "$T/ds"
        tv=$T/ds/stage3/two_view
        count_info() { find "$tv" -maxdepth 1 -name 'P1_retest_*camera_info.npy' 2>/dev/null | wc -l; }
        n0=$(count_info)
        p1_lists=$(grep -c 'P1_retest' "$T/ds/.odah/jobs/render-P1-setup1.json" 2>/dev/null)
        note "P1_retest camera_info files: $n0; render-P1 marker names P1_retest $p1_lists times"
        # A resume that redoes P1's render (its job killed): what happens to P1_retest's files?
        rm -f "$T/ds/.odah/jobs/render-P1-setup1.json"
        (cd "$T/cwd" && bounded "$LIMIT" "$BIN" pipeline "$T/in/study.toml" --out "$T/ds") >"$LOG/$CASE.resume" 2>&1
        rrc=$?
        note "resume after removing only render-P1-setup1's marker: exit $rrc, $(grep -a -m1 'jobs run' "$LOG/$CASE.resume" | cut -d';' -f1), redid: $(grep -a -o 'render-[A-Za-z0-9_]*-setup1 done' "$LOG/$CASE.resume" | cut -d' ' -f1 | paste -sd ' ' -), P1_retest camera_info files $(count_info)"
        bounded 60 "$BIN" verify "$T/ds" >"$LOG/$CASE.verify" 2>&1
        note "verify exit $? ($(tail -n1 "$LOG/$CASE.verify" | cut -c1-80))"
    fi
    emit
fi

say "done: table in $TABLE, logs in $LOG"

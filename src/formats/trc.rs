//! `.trc` marker trajectories (the Motion Analysis format OpenSim reads and
//! writes), because both the experimental markers and odah's FK output travel
//! in it.
//!
//! Layout (tab separated, LF or CRLF):
//!
//! ```text
//! PathFileType  4  (X/Y/Z)  <file name>
//! DataRate CameraRate NumFrames NumMarkers Units OrigDataRate OrigDataStartFrame OrigNumFrames
//! <values of the line above>
//! Frame#  Time  M1 _ _  M2 _ _ ...
//!         X1 Y1 Z1 X2 Y2 Z2 ...
//! <optional blank line>
//! 1  0.000  x y z  x y z ...
//! ```
//!
//! Missing marker samples are blank fields or `NaN`/`nan` (also a row cut
//! short); they are NaN in memory and written as `nan`, as OpenSim 4.6's
//! TRCFileAdapter writes them (tests/data/opensim_written.trc).

use super::osim::{fmt_f64, parse_f64};
use crate::{Error, Result};
use std::io::Write;
use std::path::Path;

/// A marker trajectory table.
#[derive(Debug, Clone)]
pub struct Trc {
    /// Text after `PathFileType\t4\t` on the first line (usually `(X/Y/Z)\tname`).
    pub path_file_type: String,
    /// Frames per second of the data.
    pub data_rate: f64,
    /// Camera rate (usually equal to `data_rate`).
    pub camera_rate: f64,
    /// Length unit of the coordinates: `mm`, `cm` or `m`.
    pub units: String,
    /// Rate of the original recording.
    pub orig_data_rate: f64,
    /// First frame number of the original recording.
    pub orig_data_start_frame: i64,
    /// Frame count of the original recording.
    pub orig_num_frames: i64,
    /// Marker labels.
    pub markers: Vec<String>,
    /// `Frame#` column.
    pub frame_numbers: Vec<i64>,
    /// `Time` column (s).
    pub times: Vec<f64>,
    /// Positions, frame-major: `data[(f * markers + m) * 3 + k]`; NaN = missing.
    pub data: Vec<f64>,
}

impl PartialEq for Trc {
    /// Bitwise-equal numbers (NaN equals NaN), so a round-trip test can compare.
    fn eq(&self, o: &Self) -> bool {
        let same = |a: &[f64], b: &[f64]| {
            a.len() == b.len()
                && a.iter()
                    .zip(b)
                    .all(|(x, y)| x.to_bits() == y.to_bits() || (x.is_nan() && y.is_nan()))
        };
        self.path_file_type == o.path_file_type
            && self.data_rate.to_bits() == o.data_rate.to_bits()
            && self.camera_rate.to_bits() == o.camera_rate.to_bits()
            && self.units == o.units
            && self.orig_data_rate.to_bits() == o.orig_data_rate.to_bits()
            && self.orig_data_start_frame == o.orig_data_start_frame
            && self.orig_num_frames == o.orig_num_frames
            && self.markers == o.markers
            && self.frame_numbers == o.frame_numbers
            && same(&self.times, &o.times)
            && same(&self.data, &o.data)
    }
}

impl Trc {
    /// A table of `markers` at `rate` Hz with no frames yet, ready to `push_frame`.
    pub fn new(markers: Vec<String>, rate: f64, units: &str, file_name: &str) -> Trc {
        Trc {
            path_file_type: format!("(X/Y/Z)\t{file_name}"),
            data_rate: rate,
            camera_rate: rate,
            units: units.to_string(),
            orig_data_rate: rate,
            orig_data_start_frame: 1,
            orig_num_frames: 0,
            markers,
            frame_numbers: vec![],
            times: vec![],
            data: vec![],
        }
    }

    /// Appends one frame (`positions.len()` must equal the marker count).
    pub fn push_frame(&mut self, time: f64, positions: &[[f64; 3]]) -> Result<()> {
        if positions.len() != self.markers.len() {
            return Err(Error::Invalid(format!(
                "frame has {} markers; the table has {}",
                positions.len(),
                self.markers.len()
            )));
        }
        let n = self.frame_numbers.len() as i64;
        self.frame_numbers.push(n + 1);
        self.times.push(time);
        self.data.extend(positions.iter().flatten());
        self.orig_num_frames = self.frame_numbers.len() as i64;
        Ok(())
    }

    /// Number of frames.
    pub fn num_frames(&self) -> usize {
        self.times.len()
    }

    /// Position of marker `m` in frame `f` (in file units).
    pub fn position(&self, f: usize, m: usize) -> [f64; 3] {
        let i = (f * self.markers.len() + m) * 3;
        [self.data[i], self.data[i + 1], self.data[i + 2]]
    }

    /// Factor converting the file's units to metres.
    pub fn to_metres(&self) -> Option<f64> {
        units_factor(&self.units)
    }
}

/// Metres per unit for `mm`, `cm`, `m` (case-insensitive).
pub fn units_factor(u: &str) -> Option<f64> {
    match u.trim().to_ascii_lowercase().as_str() {
        "mm" => Some(1e-3),
        "cm" => Some(1e-2),
        "m" => Some(1.0),
        _ => None,
    }
}

/// Reads a .trc file.
pub fn read_trc(path: &Path) -> Result<Trc> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    let text = String::from_utf8_lossy(&bytes);
    parse_trc(&text, path)
}

fn fields(line: &str) -> Vec<&str> {
    line.split('\t').map(str::trim).collect()
}

/// Parses .trc text; `path` only names the file in messages.
pub fn parse_trc(text: &str, path: &Path) -> Result<Trc> {
    let lines: Vec<&str> = text.split('\n').map(|l| l.strip_suffix('\r').unwrap_or(l)).collect();
    let err = |line: usize, msg: String| Error::format(path, format!("line {line}: {msg}"));
    let get = |i: usize| -> Result<&str> {
        lines
            .get(i)
            .copied()
            .ok_or_else(|| err(i + 1, "file ends inside the header".into()))
    };
    let l1 = get(0)?;
    // "PathFileType<ws>4<ws>(X/Y/Z)<tab>name": some writers use spaces.
    let rest = l1.trim_start();
    let Some(rest) = rest.strip_prefix("PathFileType") else {
        return Err(err(1, format!("expected 'PathFileType', found '{}'", truncate(l1))));
    };
    let rest = rest.trim_start_matches([' ', '\t']);
    let type_end = rest.find([' ', '\t']).unwrap_or(rest.len());
    let path_file_type = rest[type_end..]
        .strip_prefix([' ', '\t'])
        .unwrap_or(&rest[type_end..])
        .to_string();
    // Header keys and values: any run of tabs/spaces separates (some writers
    // put two tabs between values).
    let keys: Vec<&str> = get(1)?.split_whitespace().collect();
    let vals: Vec<&str> = get(2)?.split_whitespace().collect();
    let find = |k: &str| keys.iter().position(|x| x.eq_ignore_ascii_case(k));
    let num = |k: &str, required: bool| -> Result<Option<f64>> {
        match find(k) {
            None if required => Err(err(2, format!("header has no '{k}' field"))),
            None => Ok(None),
            Some(i) => {
                let v = vals.get(i).copied().unwrap_or("");
                parse_f64(v)
                    .map(Some)
                    .ok_or_else(|| err(3, format!("{k}: expected a number, found '{}'", truncate(v))))
            }
        }
    };
    let data_rate = num("DataRate", true)?.unwrap_or(0.0);
    let camera_rate = num("CameraRate", false)?.unwrap_or(data_rate);
    let num_markers = num("NumMarkers", true)?.unwrap_or(0.0);
    let orig_data_rate = num("OrigDataRate", false)?.unwrap_or(data_rate);
    let orig_start = num("OrigDataStartFrame", false)?.unwrap_or(1.0);
    let num_frames_hdr = num("NumFrames", true)?.unwrap_or(0.0);
    let orig_frames = num("OrigNumFrames", false)?.unwrap_or(num_frames_hdr);
    let units = match find("Units") {
        Some(i) => vals.get(i).copied().unwrap_or("").to_string(),
        None => return Err(err(2, "header has no 'Units' field".into())),
    };
    if units_factor(&units).is_none() {
        return Err(err(3, format!("Units '{}': expected mm, cm or m", truncate(&units))));
    }
    let as_int = |v: f64, what: &str, line: usize| -> Result<i64> {
        if v.fract() == 0.0 && v.abs() < 1e15 {
            Ok(v as i64)
        } else {
            Err(err(line, format!("{what}: expected an integer, found {v}")))
        }
    };
    let num_markers = as_int(num_markers, "NumMarkers", 3)?;
    if !(0..=1_000_000).contains(&num_markers) {
        return Err(err(3, format!("NumMarkers {num_markers} out of range")));
    }
    let num_markers = num_markers as usize;
    // Marker labels: every non-empty field after Frame#, Time.
    let l4 = fields(get(3)?);
    if l4.len() < 2 || !l4[0].eq_ignore_ascii_case("Frame#") {
        return Err(err(4, "expected 'Frame#\\tTime\\t<marker names>'".into()));
    }
    let markers: Vec<String> = l4[2..]
        .iter()
        .filter(|s| !s.is_empty())
        .map(|s| s.to_string())
        .collect();
    // Two columns of one name would be one marker to every later stage,
    // which would keep one of them silently.
    let mut names = std::collections::HashSet::with_capacity(markers.len());
    if let Some(m) = markers.iter().find(|m| !names.insert(m.as_str())) {
        return Err(err(4, format!("marker '{}' is named twice", truncate(m))));
    }
    if markers.len() != num_markers {
        return Err(err(
            4,
            format!("{} marker labels but NumMarkers is {num_markers}", markers.len()),
        ));
    }
    let l5 = fields(get(4)?);
    let coord_labels: Vec<&str> = l5.iter().copied().filter(|s| !s.is_empty()).collect();
    if coord_labels.len() != 3 * num_markers {
        return Err(err(
            5,
            format!(
                "{} X/Y/Z labels; expected {} (3 per marker)",
                coord_labels.len(),
                3 * num_markers
            ),
        ));
    }
    let width = 2 + 3 * num_markers;
    // Every value a row gives costs at least its tab in the file, but a row
    // cut short is padded with missing values: a few bytes of short rows
    // under a wide header would fill any memory. Values beyond one per byte
    // of the file (or a generous floor) are refused.
    let max_values = text.len().max(MAX_VALUES_FLOOR);
    let mut frame_numbers = Vec::new();
    let mut times = Vec::new();
    let mut data = Vec::new();
    let mut last_short = None;
    for (i, line) in lines.iter().enumerate().skip(5) {
        if line.trim().is_empty() {
            continue;
        }
        let f = fields(line);
        // Trailing empty fields are allowed beyond the width (editors add tabs).
        if f.len() > width && f[width..].iter().any(|s| !s.is_empty()) {
            return Err(err(
                i + 1,
                format!(
                    "{} fields; expected at most {width} (Frame#, Time, 3 per marker)",
                    f.len()
                ),
            ));
        }
        last_short = (f.len() < width).then_some(i + 1);
        if data.len() + (width - 2) > max_values {
            return Err(err(
                i + 1,
                format!(
                    "{} frames of {num_markers} markers are more values than the file's {} bytes can hold \
                     (its rows are cut short under a header of many markers); check NumMarkers and the rows",
                    times.len() + 1,
                    text.len()
                ),
            ));
        }
        let fnum = parse_f64(f[0])
            .filter(|v| v.fract() == 0.0 && v.abs() < 1e15)
            .ok_or_else(|| {
                err(
                    i + 1,
                    format!("Frame#: expected an integer, found '{}'", truncate(f[0])),
                )
            })?;
        let t = f
            .get(1)
            .and_then(|s| parse_f64(s))
            .ok_or_else(|| err(i + 1, "Time: expected a number".into()))?;
        frame_numbers.push(fnum as i64);
        times.push(t);
        for k in 2..width {
            let v = match f.get(k).copied().unwrap_or("") {
                "" => f64::NAN,
                s => parse_f64(s).ok_or_else(|| {
                    err(
                        i + 1,
                        format!("field {}: expected a number or blank, found '{}'", k + 1, truncate(s)),
                    )
                })?,
            };
            data.push(v);
        }
    }
    // A short row is a row whose last markers are missing (some writers drop
    // trailing blanks), except at the end of a file with fewer rows than its
    // NumFrames: that file was cut off inside a frame. (Fewer full rows than
    // NumFrames alone is accepted, as OpenSim does.)
    if let Some(line) = last_short {
        if (times.len() as f64) < num_frames_hdr {
            return Err(err(
                line,
                format!(
                    "the file ends inside frame {} of NumFrames {num_frames_hdr}: it is truncated",
                    times.len()
                ),
            ));
        }
    }
    Ok(Trc {
        path_file_type,
        data_rate,
        camera_rate,
        units,
        orig_data_rate,
        orig_data_start_frame: as_int(orig_start, "OrigDataStartFrame", 3)?,
        orig_num_frames: as_int(orig_frames, "OrigNumFrames", 3)?,
        markers,
        frame_numbers,
        times,
        data,
    })
}

/// The values (frames × markers × 3) a .trc may hold whatever its size:
/// 128 MiB of coordinates, 100 markers for 4 minutes at 240 Hz even if
/// every row were cut to its frame number and time.
const MAX_VALUES_FLOOR: usize = 1 << 24;

fn truncate(s: &str) -> String {
    s.chars().take(40).collect()
}

/// Writes a .trc file atomically in OpenSim's layout.
pub fn write_trc(trc: &Trc, path: &Path) -> Result<()> {
    let nm = trc.markers.len();
    if trc.data.len() != trc.times.len() * nm * 3 || trc.frame_numbers.len() != trc.times.len() {
        return Err(Error::Invalid(format!(
            "{}: table sizes are inconsistent ({} times, {} frame numbers, {} values for {nm} markers)",
            path.display(),
            trc.times.len(),
            trc.frame_numbers.len(),
            trc.data.len()
        )));
    }
    super::atomic_write(path, |w| {
        writeln!(w, "PathFileType\t4\t{}", trc.path_file_type)?;
        writeln!(
            w,
            "DataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits\tOrigDataRate\tOrigDataStartFrame\tOrigNumFrames"
        )?;
        writeln!(
            w,
            "{}\t{}\t{}\t{}\t{}\t{}\t{}\t{}",
            fmt_f64(trc.data_rate),
            fmt_f64(trc.camera_rate),
            trc.times.len(),
            nm,
            trc.units,
            fmt_f64(trc.orig_data_rate),
            trc.orig_data_start_frame,
            trc.orig_num_frames
        )?;
        write!(w, "Frame#\tTime")?;
        for m in &trc.markers {
            write!(w, "\t{m}\t\t")?;
        }
        writeln!(w)?;
        write!(w, "\t")?;
        for i in 1..=nm {
            write!(w, "\tX{i}\tY{i}\tZ{i}")?;
        }
        writeln!(w)?;
        writeln!(w)?;
        for f in 0..trc.times.len() {
            write!(w, "{}\t{}", trc.frame_numbers[f], fmt_f64(trc.times[f]))?;
            for v in &trc.data[f * nm * 3..(f + 1) * nm * 3] {
                if v.is_nan() {
                    // What OpenSim's TRCFileAdapter writes for a missing sample.
                    write!(w, "\tnan")?;
                } else {
                    write!(w, "\t{}", fmt_f64(*v))?;
                }
            }
            writeln!(w)?;
        }
        Ok(())
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    const SAMPLE: &str = "PathFileType\t4\t(X/Y/Z)\ttest.trc\r\nDataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits\tOrigDataRate\tOrigDataStartFrame\tOrigNumFrames\r\n100\t100\t2\t2\tmm\t100\t1\t2\r\nFrame#\tTime\tA\t\t\tB\t\t\r\n\t\tX1\tY1\tZ1\tX2\tY2\tZ2\r\n\r\n1\t0\t1.5\t2\t3\t\t\t\r\n2\t0.01\t1\t2\t3\tNaN\t5\t6\r\n";

    /// Round trips compare tables bit for bit, NaN (a missing marker) equal
    /// to NaN: a difference in any field makes them unequal.
    #[test]
    fn tables_are_equal_bit_for_bit_with_nan_equal_to_nan() {
        let a = parse_trc(SAMPLE, Path::new("s.trc")).unwrap();
        assert!(a.data.iter().any(|v| v.is_nan()));
        assert_eq!(a, a.clone());
        let differ = |what: &str, f: &dyn Fn(&mut Trc)| {
            let mut b = a.clone();
            f(&mut b);
            assert_ne!(a, b, "{what}");
            assert_ne!(b, a, "{what}");
        };
        differ("path", &|b| b.path_file_type.push('x'));
        differ("rate", &|b| b.data_rate = 200.0);
        differ("camera rate", &|b| b.camera_rate = 200.0);
        differ("units", &|b| b.units = "m".into());
        differ("original rate", &|b| b.orig_data_rate = 200.0);
        differ("original start", &|b| b.orig_data_start_frame = 2);
        differ("original frames", &|b| b.orig_num_frames = 3);
        differ("markers", &|b| b.markers[1] = "C".into());
        differ("frame numbers", &|b| b.frame_numbers[1] = 3);
        differ("times", &|b| b.times[0] = -0.0);
        differ("one time fewer", &|b| b.times.truncate(1));
        differ("a value", &|b| b.data[0] = 1.25);
        differ("NaN for a value", &|b| b.data[0] = f64::NAN);
        differ("a value for NaN", &|b| {
            let i = b.data.iter().position(|v| v.is_nan()).unwrap();
            b.data[i] = 0.0;
        });
        differ("one value fewer", &|b| {
            b.data.pop();
        });
    }

    #[test]
    fn reads_crlf_with_blanks_and_nan() {
        let t = parse_trc(SAMPLE, Path::new("s.trc")).unwrap();
        assert_eq!(t.markers, ["A", "B"]);
        assert_eq!(t.num_frames(), 2);
        assert_eq!(t.position(0, 0), [1.5, 2.0, 3.0]);
        assert!(t.position(0, 1).iter().all(|v| v.is_nan()));
        assert!(t.position(1, 1)[0].is_nan());
        assert_eq!(t.position(1, 1)[2], 6.0);
        assert_eq!(t.to_metres(), Some(1e-3));
    }

    #[test]
    fn short_row_is_missing_markers() {
        let s = SAMPLE.replace("1\t0\t1.5\t2\t3\t\t\t\r\n", "1\t0\t1.5\t2\t3\r\n");
        let t = parse_trc(&s, Path::new("s.trc")).unwrap();
        assert!(t.position(0, 1)[1].is_nan());
        // The last of exactly NumFrames rows short: missing markers too.
        let s = SAMPLE.replace("2\t0.01\t1\t2\t3\tNaN\t5\t6\r\n", "2\t0.01\t1\t2\t3\r\n");
        let t = parse_trc(&s, Path::new("s.trc")).unwrap();
        assert!(t.num_frames() == 2 && t.position(1, 1)[0].is_nan());
    }

    /// A file cut inside its last frame is an error; a short row inside a
    /// complete file is not.
    #[test]
    fn a_file_cut_inside_a_frame_is_truncated() {
        let three = SAMPLE.replace("100\t100\t2\t2", "100\t100\t3\t2");
        let cut = three.strip_suffix("\t5\t6\r\n").unwrap();
        let e = parse_trc(cut, Path::new("s.trc")).unwrap_err().to_string();
        assert!(
            e.contains("s.trc") && e.contains("line 8") && e.contains("truncated"),
            "{e}"
        );
        assert!(
            parse_trc(&three, Path::new("s.trc")).is_ok(),
            "full rows, NumFrames too large: as OpenSim"
        );
    }

    #[test]
    fn a_marker_named_twice_is_an_error() {
        let s = SAMPLE.replace("Time\tA\t\t\tB", "Time\tA\t\t\tA");
        let e = parse_trc(&s, Path::new("s.trc")).unwrap_err().to_string();
        assert!(e.contains("line 4") && e.contains("'A' is named twice"), "{e}");
    }

    #[test]
    fn bad_number_names_line_and_field() {
        let s = SAMPLE.replace("0.01\t1\t2", "0.01\t1\tzz");
        let e = parse_trc(&s, Path::new("s.trc")).unwrap_err().to_string();
        assert!(e.contains("s.trc") && e.contains("line 8") && e.contains("zz"), "{e}");
    }

    fn header(keys: &str, vals: &str) -> String {
        format!(
            "PathFileType  4 (X/Y/Z) h.trc\n{keys}\n{vals}\nFrame#\tTime\tA\t\t\n\t\tX1\tY1\tZ1\n\n1\t0.5\t1\t2\t3\n"
        )
    }

    fn error(text: &str) -> String {
        parse_trc(text, Path::new("h.trc")).unwrap_err().to_string()
    }

    /// Optional header fields default as OpenSim's: the rates to DataRate,
    /// the start frame to 1, the original frame count to NumFrames; keys are
    /// matched without case, values split on any run of blanks.
    #[test]
    fn optional_header_fields_take_their_defaults() {
        let t = parse_trc(
            &header("numframes\tDataRate NumMarkers\tUNITS", "1\t\t250  1\tcm"),
            Path::new("h.trc"),
        )
        .unwrap();
        assert_eq!(t.path_file_type, "(X/Y/Z) h.trc");
        assert_eq!((t.data_rate, t.camera_rate, t.orig_data_rate), (250.0, 250.0, 250.0));
        assert_eq!((t.orig_data_start_frame, t.orig_num_frames), (1, 1));
        assert_eq!((t.units.as_str(), t.to_metres()), ("cm", Some(1e-2)));
        assert_eq!(
            (t.frame_numbers.as_slice(), t.times.as_slice()),
            ([1].as_slice(), [0.5].as_slice())
        );
        assert_eq!(t.data, [1.0, 2.0, 3.0]);
        let all = "DataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits\tOrigDataRate\tOrigDataStartFrame\tOrigNumFrames";
        let t = parse_trc(&header(all, "250\t120\t1\t1\tm\t60\t7\t9"), Path::new("h.trc")).unwrap();
        assert_eq!((t.data_rate, t.camera_rate, t.orig_data_rate), (250.0, 120.0, 60.0));
        assert_eq!((t.orig_data_start_frame, t.orig_num_frames), (7, 9));
    }

    #[test]
    fn units_are_mm_cm_or_m_in_any_case() {
        for (u, f) in [("mm", 1e-3), ("CM", 1e-2), (" m ", 1.0), ("Mm", 1e-3)] {
            assert_eq!(units_factor(u), Some(f), "{u}");
        }
        for u in ["", "km", "in", "mmm"] {
            assert_eq!(units_factor(u), None, "{u}");
        }
    }

    /// Every broken header names the file, its line and what was expected.
    #[test]
    fn header_errors_name_the_line_and_field() {
        let keys = "DataRate\tNumFrames\tNumMarkers\tUnits";
        let cases = [
            (
                header("NumFrames\tNumMarkers\tUnits", "1\t1\tmm"),
                "line 2: header has no 'DataRate' field",
            ),
            (
                header("DataRate\tNumMarkers\tUnits", "1\t1\tmm"),
                "line 2: header has no 'NumFrames' field",
            ),
            (
                header("DataRate\tNumFrames\tUnits", "1\t1\tmm"),
                "line 2: header has no 'NumMarkers' field",
            ),
            (
                header("DataRate\tNumFrames\tNumMarkers", "1\t1\t1"),
                "line 2: header has no 'Units' field",
            ),
            (
                header(keys, "fast\t1\t1\tmm"),
                "line 3: DataRate: expected a number, found 'fast'",
            ),
            (
                header(keys, "100\t1\t1\tin"),
                "line 3: Units 'in': expected mm, cm or m",
            ),
            (
                header(keys, "100\t1\t1.5\tmm"),
                "line 3: NumMarkers: expected an integer, found 1.5",
            ),
            (header(keys, "100\t1\t-1\tmm"), "line 3: NumMarkers -1 out of range"),
            (
                header(keys, "100\t1\t1000001\tmm"),
                "line 3: NumMarkers 1000001 out of range",
            ),
            (
                header(keys, "100\t1\t2\tmm"),
                "line 4: 1 marker labels but NumMarkers is 2",
            ),
            (
                header(&(keys.to_owned() + "\tOrigNumFrames"), "100\t1\t1\tmm\t2.5"),
                "line 3: OrigNumFrames: expected an integer",
            ),
            (
                header(&(keys.to_owned() + "\tOrigDataStartFrame"), "100\t1\t1\tmm\t1e15"),
                "line 3: OrigDataStartFrame: expected an integer",
            ),
            ("Path 4\n".into(), "line 1: expected 'PathFileType', found 'Path 4'"),
            ("PathFileType\t4\n".into(), "line 3: file ends inside the header"),
            (
                header(keys, "100\t1\t1\tmm").replace("Frame#\tTime", "Frame\tTime"),
                "line 4: expected 'Frame#",
            ),
            (
                header(keys, "100\t1\t1\tmm").replace("Frame#\tTime\tA\t\t", "Frame#"),
                "line 4: expected 'Frame#",
            ),
            (
                header(keys, "100\t1\t1\tmm").replace("\tZ1\n", "\n"),
                "line 5: 2 X/Y/Z labels; expected 3 (3 per marker)",
            ),
        ];
        for (text, want) in cases {
            let e = error(&text);
            assert!(e.starts_with("h.trc: ") && e.contains(want), "{e}\n  wanted: {want}");
        }
        let ok = header(keys, "100\t1\t1\tmm");
        assert!(parse_trc(&ok, Path::new("h.trc")).is_ok());
        // The largest NumMarkers allowed is not refused for its size.
        let e = error(&header(keys, "100\t1\t1000000\tmm"));
        assert!(e.contains("line 4: 1 marker labels but NumMarkers is 1000000"), "{e}");
    }

    #[test]
    fn row_errors_name_the_line_and_field() {
        let ok = header("DataRate\tNumFrames\tNumMarkers\tUnits", "100\t2\t1\tmm");
        let cases = [
            (
                "1\t0.5\t1\t2\t3\n",
                "1\t0.5\t1\t2\t3\t4\n",
                "line 7: 6 fields; expected at most 5",
            ),
            ("1\t0.5", "1.5\t0.5", "line 7: Frame#: expected an integer, found '1.5'"),
            ("1\t0.5", "1e15\t0.5", "line 7: Frame#: expected an integer"),
            ("1\t0.5\t1\t2\t3\n", "1\n", "line 7: Time: expected a number"),
            (
                "1\t0.5\t1\t2\t3\n",
                "1\tnoon\t1\t2\t3\n",
                "line 7: Time: expected a number",
            ),
            (
                "\t2\t3\n",
                "\t2\tx\n",
                "line 7: field 5: expected a number or blank, found 'x'",
            ),
        ];
        for (from, to, want) in cases {
            let e = error(&ok.replace(from, to));
            assert!(e.starts_with("h.trc: ") && e.contains(want), "{e}\n  wanted: {want}");
        }
        // Empty fields past the width are what editors leave: accepted.
        let t = parse_trc(&ok.replace("\t3\n", "\t3\t\t\n"), Path::new("h.trc")).unwrap();
        assert_eq!(t.data, [1.0, 2.0, 3.0]);
    }

    /// More values than the file has bytes (rows cut short under a header of
    /// many markers) is refused before it is allocated.
    /// A trial without markers is a table of frames and times: line 4 may
    /// hold just `Frame#` and `Time`.
    #[test]
    fn a_table_of_no_markers_reads() {
        let text =
            "PathFileType\t4\nDataRate\tNumFrames\tNumMarkers\tUnits\n100\t2\t0\tm\nFrame#\tTime\n\n1\t0\n2\t0.01\n";
        let t = parse_trc(text, Path::new("z.trc")).unwrap();
        assert_eq!(
            (t.markers.len(), t.num_frames(), t.times.clone()),
            (0, 2, vec![0.0, 0.01])
        );
    }

    /// The five header lines of a table of `n` markers.
    fn header_of(n: usize) -> String {
        let mut text =
            format!("PathFileType\t4\n DataRate\tNumFrames\tNumMarkers\tUnits\n100\t1\t{n}\tmm\nFrame#\tTime");
        for m in 0..n {
            text += &format!("\tM{m}\t\t");
        }
        text += "\n";
        for m in 0..n {
            text += &format!("\tX{m}\tY{m}\tZ{m}");
        }
        text + "\n"
    }

    #[test]
    fn short_rows_cannot_claim_more_values_than_the_file_holds() {
        let n = 100_000;
        let mut text = header_of(n);
        let rows = MAX_VALUES_FLOOR / (3 * n) + 2;
        for f in 1..=rows {
            text += &format!("{f}\t0\n");
        }
        let e = error(&text);
        assert!(
            e.contains(&format!("line {}: {} frames of {n} markers", rows + 4, rows - 1))
                && e.contains("more values than the file's"),
            "{e}"
        );
        // One row fewer fits.
        let cut = text.rsplit_once(&format!("{}\t0\n", rows - 1)).unwrap().0.to_string();
        assert!(parse_trc(&cut, Path::new("h.trc")).is_ok());
        // At the bound exactly: 723 frames of 7,735 markers are 2^24 − 1
        // values, within it; a 724th is not.
        let n = 7_735;
        let text = header_of(n);
        let rows: String = (1..=723).map(|f| format!("{f}\t0\n")).collect();
        assert_eq!(723 * 3 * n, MAX_VALUES_FLOOR - 1);
        let t = parse_trc(&(text.clone() + &rows), Path::new("h.trc")).unwrap();
        assert_eq!(t.num_frames(), 723);
        assert!(parse_trc(&(text + &rows + "724\t0\n"), Path::new("h.trc")).is_err());
    }

    #[test]
    fn push_frame_numbers_frames_from_one() {
        let mut t = Trc::new(vec!["A".into(), "B".into()], 240.0, "m", "x.trc");
        assert_eq!(t.path_file_type, "(X/Y/Z)\tx.trc");
        t.push_frame(0.0, &[[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]]).unwrap();
        t.push_frame(0.5, &[[7.0, 8.0, 9.0], [f64::NAN; 3]]).unwrap();
        assert_eq!(t.frame_numbers, [1, 2]);
        assert_eq!((t.num_frames(), t.orig_num_frames), (2, 2));
        assert_eq!(t.position(1, 0), [7.0, 8.0, 9.0]);
        assert_eq!(t.position(0, 1), [4.0, 5.0, 6.0]);
        let e = t.push_frame(1.0, &[[0.0; 3]]).unwrap_err().to_string();
        assert!(e.contains("frame has 1 markers; the table has 2"), "{e}");
        assert_eq!(t.num_frames(), 2);
    }

    /// The layout OpenSim 4.6 writes (tests/data/opensim_written.trc), byte
    /// for byte but for its trailing tabs, which readers ignore.
    #[test]
    fn written_files_are_opensims_layout() {
        let mut t = Trc::new(vec!["M1".into(), "M2".into()], 100.0, "mm", "w.trc");
        t.push_frame(0.0, &[[1.0, 2.0, 3.0], [4.0, 5.5, 6.25]]).unwrap();
        t.push_frame(0.01, &[[2.0, -0.0, 1e-7], [f64::NAN; 3]]).unwrap();
        t.orig_data_start_frame = 0;
        let path = std::env::temp_dir().join(format!("odah-trc-{}-w.trc", std::process::id()));
        write_trc(&t, &path).unwrap();
        let text = std::fs::read_to_string(&path).unwrap();
        std::fs::remove_file(&path).ok();
        let want = "PathFileType\t4\t(X/Y/Z)\tw.trc\n\
            DataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits\tOrigDataRate\tOrigDataStartFrame\tOrigNumFrames\n\
            100\t100\t2\t2\tmm\t100\t0\t2\n\
            Frame#\tTime\tM1\t\t\tM2\t\t\n\
            \t\tX1\tY1\tZ1\tX2\tY2\tZ2\n\
            \n\
            1\t0\t1\t2\t3\t4\t5.5\t6.25\n\
            2\t0.01\t2\t-0\t1e-7\tnan\tnan\tnan\n";
        assert_eq!(text, want);
        assert_eq!(parse_trc(&text, &path).unwrap(), t);
        t.data.pop();
        let e = write_trc(&t, &path).unwrap_err().to_string();
        assert!(
            e.contains("table sizes are inconsistent (2 times, 2 frame numbers, 11 values for 2 markers)"),
            "{e}"
        );
        assert!(!path.exists(), "nothing is written for an inconsistent table");
        t.data.push(0.0);
        t.frame_numbers.pop();
        assert!(write_trc(&t, &path).is_err());
    }
}

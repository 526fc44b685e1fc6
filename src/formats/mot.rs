//! OpenSim `.mot` / `.sto` tables (Storage files): IK and scaling results,
//! model marker locations, any time series OpenSim writes.
//!
//! ```text
//! Coordinates            <- name (version 1; optional in later versions)
//! version=1              <- key=value header lines (nRows, nColumns, inDegrees,
//! nRows=238                 DataType, OpenSimVersion, ...)
//! nColumns=40
//! inDegrees=yes
//! <free text lines>
//! endheader
//! time<TAB>pelvis_tilt<TAB>...
//! 0.0<TAB>2.25<TAB>...
//! ```
//!
//! Version 1 files (OpenSim 3 and the 4.x `Storage` class) put the name on the
//! first line; later `STOFileAdapter` files (version=3/4 with `DataType=double`)
//! have only key=value lines. Both are read and written back line for line;
//! `nRows`/`nColumns` are rewritten from the data. Only scalar (`double`)
//! tables are supported: a `DataType` of Vec3 etc. is an error.

use super::osim::{fmt_f64, parse_f64};
use crate::{Error, Result};
use std::io::Write;
use std::path::Path;

/// One header line before `endheader`.
#[derive(Debug, Clone, PartialEq)]
pub enum HeaderLine {
    /// `key=value`.
    KeyValue(String, String),
    /// Any other text (the name line, comments, blank lines).
    Text(String),
}

/// A Storage table.
#[derive(Debug, Clone)]
pub struct Storage {
    /// Header lines in order (the first `Text` of a version 1 file is its name).
    pub header: Vec<HeaderLine>,
    /// Column labels (the first is normally `time`).
    pub labels: Vec<String>,
    /// Row-major values, `labels.len()` per row.
    pub data: Vec<f64>,
}

impl PartialEq for Storage {
    fn eq(&self, o: &Self) -> bool {
        self.header == o.header
            && self.labels == o.labels
            && self.data.len() == o.data.len()
            && self
                .data
                .iter()
                .zip(&o.data)
                .all(|(a, b)| a.to_bits() == b.to_bits() || (a.is_nan() && b.is_nan()))
    }
}

impl Storage {
    /// A version-1 table as OpenSim's Storage class writes it.
    pub fn new(name: &str, labels: Vec<String>, in_degrees: bool) -> Storage {
        Storage {
            header: vec![
                HeaderLine::Text(name.to_string()),
                HeaderLine::KeyValue("version".into(), "1".into()),
                HeaderLine::KeyValue("nRows".into(), "0".into()),
                HeaderLine::KeyValue("nColumns".into(), labels.len().to_string()),
                HeaderLine::KeyValue("inDegrees".into(), if in_degrees { "yes" } else { "no" }.into()),
            ],
            labels,
            data: vec![],
        }
    }

    /// Value of a `key=value` header line.
    pub fn get(&self, key: &str) -> Option<&str> {
        self.header.iter().find_map(|h| match h {
            HeaderLine::KeyValue(k, v) if k == key => Some(v.as_str()),
            _ => None,
        })
    }

    /// `inDegrees` read strictly: None when absent, an error naming the value
    /// when it is neither yes/true nor no/false (which [`Storage::in_degrees`]
    /// would read as radians).
    pub fn in_degrees_checked(&self) -> std::result::Result<Option<bool>, String> {
        match self.get("inDegrees").map(str::trim) {
            None => Ok(None),
            Some(v) if v.eq_ignore_ascii_case("yes") || v.eq_ignore_ascii_case("true") => Ok(Some(true)),
            Some(v) if v.eq_ignore_ascii_case("no") || v.eq_ignore_ascii_case("false") => Ok(Some(false)),
            Some(v) => Err(format!("inDegrees={v}: expected yes or no (the angle unit)")),
        }
    }

    /// `inDegrees` (None when absent).
    pub fn in_degrees(&self) -> Option<bool> {
        self.get("inDegrees")
            .map(|v| v.eq_ignore_ascii_case("yes") || v.eq_ignore_ascii_case("true"))
    }

    /// `version` (None when absent).
    pub fn version(&self) -> Option<u32> {
        self.get("version").and_then(|v| v.trim().parse().ok())
    }

    /// Number of rows.
    pub fn num_rows(&self) -> usize {
        if self.labels.is_empty() {
            0
        } else {
            self.data.len() / self.labels.len()
        }
    }

    /// Row `r`.
    pub fn row(&self, r: usize) -> &[f64] {
        let n = self.labels.len();
        &self.data[r * n..(r + 1) * n]
    }

    /// Index of a column.
    pub fn column(&self, label: &str) -> Option<usize> {
        self.labels.iter().position(|l| l == label)
    }

    /// Appends a row.
    pub fn push_row(&mut self, row: &[f64]) -> Result<()> {
        if row.len() != self.labels.len() {
            return Err(Error::Invalid(format!(
                "row has {} values; the table has {} columns",
                row.len(),
                self.labels.len()
            )));
        }
        self.data.extend_from_slice(row);
        Ok(())
    }
}

/// Reads a .mot or .sto file.
pub fn read_mot(path: &Path) -> Result<Storage> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    parse_mot(&String::from_utf8_lossy(&bytes), path)
}

/// Parses .mot/.sto text; `path` only names the file in messages.
pub fn parse_mot(text: &str, path: &Path) -> Result<Storage> {
    let err = |line: usize, msg: String| Error::format(path, format!("line {line}: {msg}"));
    let mut lines = text.split('\n').map(|l| l.strip_suffix('\r').unwrap_or(l)).enumerate();
    let mut header = Vec::new();
    let mut ended = false;
    for (_, l) in lines.by_ref() {
        if l.trim().eq_ignore_ascii_case("endheader") {
            ended = true;
            break;
        }
        match l.split_once('=') {
            Some((k, v)) if !k.trim().is_empty() && !k.contains(char::is_whitespace) => {
                header.push(HeaderLine::KeyValue(k.to_string(), v.to_string()))
            }
            _ => header.push(HeaderLine::Text(l.to_string())),
        }
        if header.len() > 100_000 {
            break;
        }
    }
    if !ended {
        return Err(err(header.len() + 1, "no 'endheader' line".into()));
    }
    let mut st = Storage {
        header,
        labels: vec![],
        data: vec![],
    };
    if let Some(dt) = st.get("DataType") {
        if !dt.trim().eq_ignore_ascii_case("double") {
            return Err(Error::format(
                path,
                format!("DataType={dt}: only scalar (double) tables are supported"),
            ));
        }
    }
    let (li, label_line) = loop {
        match lines.next() {
            Some((_, l)) if l.trim().is_empty() => continue,
            Some(x) => break x,
            None => return Err(err(st.header.len() + 2, "no column labels after endheader".into())),
        }
    };
    st.labels = if label_line.contains('\t') {
        label_line.split('\t').map(|s| s.trim().to_string()).collect()
    } else {
        label_line.split_whitespace().map(str::to_string).collect()
    };
    while st.labels.last().is_some_and(|s| s.is_empty()) {
        st.labels.pop();
    }
    if st.labels.iter().any(|s| s.is_empty()) {
        return Err(err(li + 1, "empty column label".into()));
    }
    let n = st.labels.len();
    if let Some(nc) = st.get("nColumns") {
        match nc.trim().parse::<usize>() {
            Ok(v) if v == n => {}
            Ok(v) => {
                return Err(err(
                    li + 1,
                    format!("{n} column labels but the header says nColumns={v}"),
                ))
            }
            Err(_) => return Err(Error::format(path, format!("nColumns={nc}: expected an integer"))),
        }
    }
    for (i, l) in lines {
        if l.trim().is_empty() {
            continue;
        }
        let before = st.data.len();
        for tok in l.split_whitespace() {
            let v = parse_f64(tok).ok_or_else(|| {
                err(
                    i + 1,
                    format!(
                        "expected a number, found '{}'",
                        tok.chars().take(40).collect::<String>()
                    ),
                )
            })?;
            st.data.push(v);
        }
        let got = st.data.len() - before;
        if got != n {
            return Err(err(i + 1, format!("{got} values; expected {n} (one per column label)")));
        }
    }
    if let Some(nr) = st.get("nRows") {
        match nr.trim().parse::<usize>() {
            Ok(v) if v == st.num_rows() => {}
            Ok(v) => {
                return Err(Error::format(
                    path,
                    format!("header says nRows={v} but the file has {} data rows", st.num_rows()),
                ))
            }
            Err(_) => return Err(Error::format(path, format!("nRows={nr}: expected an integer"))),
        }
    }
    Ok(st)
}

/// Writes a .mot/.sto file atomically (nRows/nColumns set from the data).
pub fn write_mot(st: &Storage, path: &Path) -> Result<()> {
    let n = st.labels.len();
    if n == 0 || !st.data.len().is_multiple_of(n) {
        return Err(Error::Invalid(format!(
            "{}: {} values do not fill rows of {n} columns",
            path.display(),
            st.data.len()
        )));
    }
    super::atomic_write(path, |w| {
        for h in &st.header {
            match h {
                HeaderLine::KeyValue(k, _) if k == "nRows" => writeln!(w, "nRows={}", st.num_rows())?,
                HeaderLine::KeyValue(k, _) if k == "nColumns" => writeln!(w, "nColumns={n}")?,
                HeaderLine::KeyValue(k, v) => writeln!(w, "{k}={v}")?,
                HeaderLine::Text(t) => writeln!(w, "{t}")?,
            }
        }
        writeln!(w, "endheader")?;
        writeln!(w, "{}", st.labels.join("\t"))?;
        for r in 0..st.num_rows() {
            let row: Vec<String> = st.row(r).iter().map(|v| fmt_f64(*v)).collect();
            writeln!(w, "{}", row.join("\t"))?;
        }
        Ok(())
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reads_version_1_and_adapter_layouts() {
        let v1 = "Coordinates\nversion=1\nnRows=2\nnColumns=3\ninDegrees=yes\n\nUnits are S.I.\nendheader\ntime\ta\tb\n0\t1\t2\n0.1\t3\t4\n";
        let s = parse_mot(v1, Path::new("a.mot")).unwrap();
        assert_eq!(s.in_degrees(), Some(true));
        assert_eq!(s.version(), Some(1));
        assert_eq!(s.row(1), [0.1, 3.0, 4.0]);
        let v4 = "inDegrees=no\nDataType=double\nversion=3\nOpenSimVersion=4.5\nendheader\ntime a\n0 1\n";
        let s = parse_mot(v4, Path::new("b.sto")).unwrap();
        assert_eq!(s.labels, ["time", "a"]);
        assert_eq!(s.in_degrees(), Some(false));
    }

    #[test]
    fn short_row_and_bad_counts_are_errors() {
        let bad = "x\nnColumns=2\nendheader\ntime\ta\n0\n";
        let e = parse_mot(bad, Path::new("c.mot")).unwrap_err().to_string();
        assert!(e.contains("line 5") && e.contains("expected 2"), "{e}");
        let bad = "x\nnRows=3\nendheader\ntime\ta\n0 1\n";
        assert!(parse_mot(bad, Path::new("c.mot")).is_err());
        assert!(parse_mot("no end\n", Path::new("c.mot")).is_err());
    }

    fn error(text: &str) -> String {
        parse_mot(text, Path::new("e.mot")).unwrap_err().to_string()
    }

    #[test]
    fn header_lines_are_key_values_or_text_and_are_written_back_in_order() {
        let text = "Coordinates\nversion=1\nnRows=9\nnColumns=9\ninDegrees=yes\nsome key=1\n=x\nname= value \nendheader\ntime\ta\n0\t1\n\n0.5\t-2\n";
        let text = text.replace("nRows=9\nnColumns=9", "nRows=2\nnColumns=2");
        let st = parse_mot(&text, Path::new("h.mot")).unwrap();
        use HeaderLine::*;
        assert_eq!(
            st.header,
            [
                Text("Coordinates".into()),
                KeyValue("version".into(), "1".into()),
                KeyValue("nRows".into(), "2".into()),
                KeyValue("nColumns".into(), "2".into()),
                KeyValue("inDegrees".into(), "yes".into()),
                Text("some key=1".into()),
                Text("=x".into()),
                KeyValue("name".into(), " value ".into()),
            ]
        );
        assert_eq!(st.get("name"), Some(" value "));
        assert_eq!(st.data, [0.0, 1.0, 0.5, -2.0]);
        let mut st = st;
        st.push_row(&[1.0, 1e-7]).unwrap();
        let e = st.push_row(&[1.0]).unwrap_err().to_string();
        assert!(e.contains("row has 1 values; the table has 2 columns"), "{e}");
        let path = std::env::temp_dir().join(format!("odah-mot-{}-h.mot", std::process::id()));
        write_mot(&st, &path).unwrap();
        let written = std::fs::read_to_string(&path).unwrap();
        std::fs::remove_file(&path).ok();
        assert_eq!(
            written,
            "Coordinates\nversion=1\nnRows=3\nnColumns=2\ninDegrees=yes\nsome key=1\n=x\nname= value \n\
             endheader\ntime\ta\n0\t1\n0.5\t-2\n1\t1e-7\n"
        );
        let back = parse_mot(&written, &path).unwrap();
        assert_eq!((&back.labels, back.get("nRows")), (&st.labels, Some("3")));
        assert_eq!(back.data, st.data);
    }

    #[test]
    fn a_new_table_is_opensims_version_1() {
        let mut st = Storage::new("Coordinates", vec!["time".into(), "q".into()], false);
        assert_eq!(
            (st.version(), st.in_degrees(), st.num_rows()),
            (Some(1), Some(false), 0)
        );
        assert_eq!(st.get("nColumns"), Some("2"));
        assert_eq!((st.column("q"), st.column("x")), (Some(1), None));
        st.push_row(&[0.0, 1.0]).unwrap();
        st.push_row(&[0.1, 2.0]).unwrap();
        assert_eq!((st.num_rows(), st.row(1)), (2, [0.1, 2.0].as_slice()));
        assert_eq!(Storage::new("x", vec![], true).in_degrees(), Some(true));
        assert_eq!(Storage::new("x", vec![], true).num_rows(), 0);
    }

    /// Round trips compare tables bit for bit, with NaN (a missing value)
    /// equal to NaN: any other difference makes them unequal.
    #[test]
    fn tables_are_equal_bit_for_bit_with_nan_equal_to_nan() {
        let mut a = Storage::new("x", vec!["time".into(), "a".into()], true);
        a.push_row(&[0.0, f64::NAN]).unwrap();
        a.push_row(&[0.1, 0.0]).unwrap();
        assert_eq!(a, a.clone());
        let differ = |f: &dyn Fn(&mut Storage)| {
            let mut b = a.clone();
            f(&mut b);
            assert_ne!(a, b);
            assert_ne!(b, a);
        };
        differ(&|b| b.header.push(HeaderLine::Text("more".into())));
        differ(&|b| b.labels[1] = "b".into());
        differ(&|b| b.data.truncate(2));
        differ(&|b| b.data.push(1.0));
        differ(&|b| b.data[3] = -0.0);
        differ(&|b| b.data[1] = 0.0);
        differ(&|b| b.data[3] = f64::NAN);
        differ(&|b| b.data[2] = 0.1 + f64::EPSILON);
    }

    #[test]
    fn in_degrees_and_version_are_read_as_written() {
        let with = |kv: &str| parse_mot(&format!("{kv}\nendheader\ntime\n0\n"), Path::new("d.mot")).unwrap();
        for (v, want) in [
            ("yes", Some(true)),
            (" TRUE ", Some(true)),
            ("No", Some(false)),
            ("false", Some(false)),
        ] {
            assert_eq!(with(&format!("inDegrees={v}")).in_degrees_checked(), Ok(want), "{v}");
        }
        assert_eq!(with("x").in_degrees_checked(), Ok(None));
        assert_eq!(with("x").in_degrees(), None);
        let e = with("inDegrees=deg").in_degrees_checked().unwrap_err();
        assert_eq!(e, "inDegrees=deg: expected yes or no (the angle unit)");
        assert_eq!(with("inDegrees=deg").in_degrees(), Some(false));
        assert_eq!(with("inDegrees=True").in_degrees(), Some(true));
        assert_eq!(with("version= 4 ").version(), Some(4));
        assert_eq!(with("version=x").version(), None);
        assert_eq!(with("x").version(), None);
    }

    /// Every broken table names the file and, where there is one, the line.
    #[test]
    fn errors_name_the_file_line_and_what_was_expected() {
        let cases = [
            ("a\nb", "e.mot: line 3: no 'endheader' line"),
            (
                "DataType=Vec3\nendheader\ntime\n",
                "e.mot: DataType=Vec3: only scalar (double) tables are supported",
            ),
            ("x\ny\nendheader\n\n", "e.mot: line 4: no column labels after endheader"),
            (
                "x\ny\nz\nendheader\n",
                "e.mot: line 5: no column labels after endheader",
            ),
            ("endheader\ntime\t\ta\n", "e.mot: line 2: empty column label"),
            (
                "nColumns=3\nendheader\n\ntime\ta\n",
                "e.mot: line 4: 2 column labels but the header says nColumns=3",
            ),
            (
                "nColumns=two\nendheader\ntime\ta\n",
                "e.mot: nColumns=two: expected an integer",
            ),
            (
                "endheader\ntime\ta\n0\t1\n\n0\tx1\n",
                "e.mot: line 5: expected a number, found 'x1'",
            ),
            (
                "endheader\ntime\ta\n0\t1\t2\n",
                "e.mot: line 3: 3 values; expected 2 (one per column label)",
            ),
            (
                "nRows=2\nendheader\ntime\ta\n0\t1\n",
                "e.mot: header says nRows=2 but the file has 1 data rows",
            ),
            (
                "nRows=-1\nendheader\ntime\ta\n0\t1\n",
                "e.mot: nRows=-1: expected an integer",
            ),
        ];
        for (text, want) in cases {
            let e = error(text);
            assert!(e.contains(want), "{e}\n  wanted: {want}");
        }
        // Trailing empty labels (a trailing tab) are no columns; labels
        // without tabs split on blanks; DataType double in any case.
        let st = parse_mot("DataType= Double\nendheader\ntime\ta\t\t\n0\t1\n", Path::new("e.mot")).unwrap();
        assert_eq!(st.labels, ["time", "a"]);
        let st = parse_mot("endheader\ntime  a   b\n0 1 2\n", Path::new("e.mot")).unwrap();
        assert_eq!(st.labels, ["time", "a", "b"]);
        // A header that never ends stops being read.
        let e = error(&"x\n".repeat(100_005));
        assert!(e.contains("line 100002: no 'endheader' line"), "{e}");
    }

    /// nRows and nColumns are written from the data, whatever the header
    /// held (a table read, then grown or cut).
    #[test]
    fn row_and_column_counts_are_written_from_the_data() {
        let path = std::env::temp_dir().join(format!("odah-mot-{}-counts.mot", std::process::id()));
        let mut st = Storage::new("x", vec!["time".into(), "a".into()], true);
        for h in &mut st.header {
            match h {
                HeaderLine::KeyValue(k, v) if k == "nRows" => *v = "7".into(),
                HeaderLine::KeyValue(k, v) if k == "nColumns" => *v = "9".into(),
                _ => {}
            }
        }
        st.push_row(&[0.0, 1.0]).unwrap();
        st.push_row(&[0.1, 2.0]).unwrap();
        write_mot(&st, &path).unwrap();
        let back = std::fs::read_to_string(&path).unwrap();
        std::fs::remove_file(&path).ok();
        assert!(
            back.starts_with("x\nversion=1\nnRows=2\nnColumns=2\ninDegrees=yes\nendheader\n"),
            "{back}"
        );
    }

    #[test]
    fn tables_that_do_not_fill_their_rows_are_not_written() {
        let path = std::env::temp_dir().join(format!("odah-mot-{}-bad.mot", std::process::id()));
        let mut st = Storage::new("x", vec!["time".into(), "a".into()], true);
        st.data = vec![1.0, 2.0, 3.0];
        let e = write_mot(&st, &path).unwrap_err().to_string();
        assert!(e.contains("3 values do not fill rows of 2 columns"), "{e}");
        st.labels.clear();
        st.data.clear();
        assert!(write_mot(&st, &path).is_err(), "no columns");
        assert!(!path.exists());
    }
}

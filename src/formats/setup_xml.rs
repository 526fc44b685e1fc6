//! Reading OpenSim tool setup files (IK, Scale): element lookup with errors
//! that name the file, the element path and the line, and path resolution
//! relative to the setup file, as OpenSim resolves them.

use crate::{Error, Result};
use roxmltree::{Document, Node};
use std::path::{Path, PathBuf};

/// A parsed setup document and where it came from.
pub(crate) struct SetupDoc<'i> {
    pub doc: Document<'i>,
    pub path: PathBuf,
}

pub(crate) type N<'a, 'i> = Node<'a, 'i>;

impl<'i> SetupDoc<'i> {
    pub fn parse(text: &'i str, path: &Path) -> Result<SetupDoc<'i>> {
        let doc = Document::parse_with_options(
            text,
            roxmltree::ParsingOptions {
                allow_dtd: false,
                nodes_limit: 5_000_000,
                ..Default::default()
            },
        )
        .map_err(|e| Error::format(path, format!("not well-formed XML: {e}")))?;
        Ok(SetupDoc {
            doc,
            path: path.to_path_buf(),
        })
    }

    /// The tool element (`<OpenSimDocument><Tool>` or a bare `<Tool>`).
    pub fn tool(&self, tag: &str) -> Result<N<'_, 'i>> {
        let root = self.doc.root_element();
        if root.tag_name().name() == tag {
            return Ok(root);
        }
        child(root, tag).ok_or_else(|| self.err(root, format!("no <{tag}> element; is this a {tag} setup file?")))
    }

    pub fn err(&self, n: N, msg: impl std::fmt::Display) -> Error {
        let pos = self.doc.text_pos_at(n.range().start);
        Error::format(&self.path, format!("line {}: {}: {msg}", pos.row, xml_path(n)))
    }

    pub fn text(&self, n: N) -> String {
        n.text().unwrap_or("").trim().to_string()
    }

    pub fn numbers(&self, n: N) -> Result<Vec<f64>> {
        n.text()
            .unwrap_or("")
            .split(|c: char| c.is_whitespace() || c == ',')
            .filter(|s| !s.is_empty())
            .map(|s| parse_number(s).ok_or_else(|| self.err(n, format!("expected numbers, found '{s}'"))))
            .collect()
    }

    pub fn number(&self, n: N) -> Result<f64> {
        let v = self.numbers(n)?;
        match v.as_slice() {
            [x] => Ok(*x),
            _ => Err(self.err(n, format!("expected one number, found {}", v.len()))),
        }
    }

    pub fn boolean(&self, n: N) -> Result<bool> {
        match self.text(n).to_ascii_lowercase().as_str() {
            "true" | "1" => Ok(true),
            "false" | "0" => Ok(false),
            t => Err(self.err(n, format!("expected true or false, found '{t}'"))),
        }
    }

    /// Optional child number.
    pub fn opt_number(&self, parent: N, tag: &str) -> Result<Option<f64>> {
        child(parent, tag).map(|c| self.number(c)).transpose()
    }

    /// Optional child boolean.
    pub fn opt_bool(&self, parent: N, tag: &str) -> Result<Option<bool>> {
        child(parent, tag).map(|c| self.boolean(c)).transpose()
    }

    /// A file name child: `None` when absent, empty or `Unassigned`; else
    /// resolved against the setup file's directory.
    pub fn opt_file(&self, parent: N, tag: &str) -> Option<PathBuf> {
        let t = self.text(child(parent, tag)?);
        if t.is_empty() || t.eq_ignore_ascii_case("unassigned") {
            return None;
        }
        Some(self.resolve(&t))
    }

    pub fn resolve(&self, t: &str) -> PathBuf {
        let p = PathBuf::from(t.replace('\\', "/"));
        if p.is_absolute() {
            p
        } else {
            self.dir().join(p)
        }
    }

    pub fn dir(&self) -> PathBuf {
        self.path
            .parent()
            .filter(|p| !p.as_os_str().is_empty())
            .map(Path::to_path_buf)
            .unwrap_or_else(|| PathBuf::from("."))
    }

    /// `<time_range>`: `None` when absent or OpenSim's "unset" `-1 -1`.
    pub fn time_range(&self, parent: N) -> Result<Option<[f64; 2]>> {
        let Some(n) = child(parent, "time_range") else {
            return Ok(None);
        };
        let v = self.numbers(n)?;
        match v.as_slice() {
            [] => Ok(None),
            [a, b] if *a == -1.0 && *b == -1.0 => Ok(None),
            [a, b] if a <= b => Ok(Some([*a, *b])),
            [a, b] => Err(self.err(n, format!("start {a} is after end {b}"))),
            _ => Err(self.err(n, format!("expected two numbers, found {}", v.len()))),
        }
    }
}

/// OpenSim writes `Inf`, `inf`, `NaN` too.
pub(crate) fn parse_number(s: &str) -> Option<f64> {
    match s.to_ascii_lowercase().as_str() {
        "inf" | "infinity" | "+inf" => Some(f64::INFINITY),
        "-inf" | "-infinity" => Some(f64::NEG_INFINITY),
        _ => s.parse().ok(),
    }
}

/// Element children only (no text or comments).
pub(crate) fn children<'a, 'i>(n: N<'a, 'i>) -> impl Iterator<Item = N<'a, 'i>> {
    n.children().filter(|c| c.is_element())
}

/// The first child element named `tag`.
pub(crate) fn child<'a, 'i>(n: N<'a, 'i>, tag: &str) -> Option<N<'a, 'i>> {
    children(n).find(|c| c.tag_name().name() == tag)
}

/// The `objects` of an OpenSim Set element.
pub(crate) fn set_objects<'a, 'i>(n: N<'a, 'i>) -> Vec<N<'a, 'i>> {
    child(n, "objects").map(|o| children(o).collect()).unwrap_or_default()
}

/// `/OpenSimDocument/Model[@name='x']/...`: where an element sits, for errors.
pub(crate) fn xml_path(n: N) -> String {
    let mut parts = Vec::new();
    let mut cur = Some(n);
    while let Some(c) = cur {
        if c.is_element() {
            let tag = c.tag_name().name();
            match c.attribute("name") {
                Some(name) => parts.push(format!("{tag}[@name='{name}']")),
                None => parts.push(tag.to_string()),
            }
        }
        cur = c.parent();
    }
    parts.reverse();
    format!("/{}", parts.join("/"))
}

/// Reads a whole setup file, naming it on failure.
pub(crate) fn read_text(path: &Path) -> Result<String> {
    std::fs::read_to_string(path).map_err(|e| Error::io(path, e))
}

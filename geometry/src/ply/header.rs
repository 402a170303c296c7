//! The PLY header: the body's format and the elements with their properties, in file
//! order.

use std::fmt;

use super::{Endian, Scalar};

/// How the body is encoded.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Format {
    /// Whitespace-separated numbers.
    Ascii,
    /// Packed values in the given byte order.
    Binary(Endian),
}

/// What one property holds.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Kind {
    /// One value.
    Scalar(Scalar),
    /// A count, then that many items.
    List {
        /// The type of the count.
        count: Scalar,
        /// The type of each item.
        item: Scalar,
    },
}

/// One property of an element.
#[derive(Clone, Debug, PartialEq)]
pub struct Property {
    /// Its name (`x`, `vertex_indices`, …).
    pub name: String,
    /// Scalar or list, and of which types.
    pub kind: Kind,
}

/// One element of the header.
#[derive(Clone, Debug, PartialEq)]
pub struct Element {
    /// Its name (`vertex`, `face`, …).
    pub name: String,
    /// How many items the header declares (not trusted: see `Body::check_room`).
    pub count: u64,
    /// Its properties, in the order each item stores them.
    pub properties: Vec<Property>,
    /// Its `element` line in the header (1-based), for messages.
    pub line: usize,
}

impl Element {
    /// The fewest bytes one item can take: in binary its scalars and list counts (every
    /// list empty); in ASCII one character and one separator per value.
    pub fn min_size(&self, format: Format) -> usize {
        self.properties
            .iter()
            .map(|p| match (format, p.kind) {
                (Format::Ascii, _) => 2,
                (_, Kind::Scalar(s) | Kind::List { count: s, .. }) => s.size(),
            })
            .sum()
    }

    /// The size of every item in a binary body, when all its properties are scalars.
    pub fn fixed_size(&self) -> Option<usize> {
        self.properties
            .iter()
            .map(|p| match p.kind {
                Kind::Scalar(s) => Some(s.size()),
                Kind::List { .. } => None,
            })
            .sum()
    }
}

/// A parsed header.
#[derive(Clone, Debug, PartialEq)]
pub struct Header {
    /// The body's encoding.
    pub format: Format,
    /// The elements, in file order.
    pub elements: Vec<Element>,
    /// Offset of the first body byte in the file.
    pub body_start: usize,
    /// The number of header lines (`end_header` included), so that ASCII body lines
    /// are counted from the start of the file.
    pub lines: usize,
}

/// What is wrong with a header.
#[derive(Clone, Debug, PartialEq)]
pub enum HeaderProblem {
    /// The file ends before an `end_header` line.
    NoEndHeader,
    /// A header line is not UTF-8.
    NotText,
    /// The first line (given) is not `ply`.
    NotPly(String),
    /// A `format` line names an encoding other than the three.
    UnknownFormat(String),
    /// A `format` line gives a version other than 1.0.
    UnsupportedVersion(String),
    /// An `element` line's count is not a number.
    BadCount {
        /// The element's name.
        element: String,
        /// The count as written.
        text: String,
    },
    /// A `property` line names an unknown type.
    UnknownType(String),
    /// A `property` line has neither two words nor `list` and four.
    MalformedProperty(String),
    /// A `property` line comes before any `element` line.
    PropertyBeforeElement,
    /// A line that is none of the PLY header keywords.
    NotHeaderLine(String),
    /// `end_header` comes without a `format` line before it.
    NoFormat,
}

impl fmt::Display for HeaderProblem {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::NoEndHeader => write!(f, "the PLY header has no end_header line"),
            Self::NotText => write!(f, "the PLY header is not text"),
            Self::NotPly(l) => write!(f, "not a PLY file: the first line is '{l}', not 'ply'"),
            Self::UnknownFormat(n) => write!(f, "unknown PLY format '{n}'"),
            Self::UnsupportedVersion(v) => {
                write!(f, "unsupported PLY version '{v}' (only 1.0)")
            }
            Self::BadCount { element, text } => {
                write!(f, "element {element}: count is not a number: '{text}'")
            }
            Self::UnknownType(t) => write!(f, "unknown property type '{t}'"),
            Self::MalformedProperty(l) => write!(f, "malformed property line: '{l}'"),
            Self::PropertyBeforeElement => write!(f, "property before any element"),
            Self::NotHeaderLine(l) => write!(f, "not a PLY header line: '{l}'"),
            Self::NoFormat => write!(f, "the header has no format line"),
        }
    }
}

/// A header error: what, and on which line (`None` when the file has no header end).
#[derive(Clone, Debug, PartialEq)]
pub struct HeaderError {
    /// The 1-based header line, if the problem is on one.
    pub line: Option<usize>,
    /// What is wrong.
    pub problem: HeaderProblem,
}

impl Header {
    /// Parses the header at the start of `bytes`. Lines end in LF or CRLF; words are
    /// separated by any ASCII whitespace.
    pub fn parse(bytes: &[u8]) -> Result<Header, HeaderError> {
        let mut draft = Draft::default();
        let mut pos = 0;
        let mut number = 0;
        loop {
            let Some(len) = bytes
                .get(pos..)
                .and_then(|r| r.iter().position(|&b| b == b'\n'))
            else {
                return Err(HeaderError {
                    line: None,
                    problem: HeaderProblem::NoEndHeader,
                });
            };
            let raw = bytes.get(pos..pos + len).unwrap_or(&[]);
            pos += len + 1;
            number += 1;
            let at = |problem| HeaderError {
                line: Some(number),
                problem,
            };
            let line = std::str::from_utf8(raw)
                .map_err(|_| at(HeaderProblem::NotText))?
                .trim_ascii();
            if draft.line(number, line).map_err(at)? {
                let format = draft.format.ok_or_else(|| at(HeaderProblem::NoFormat))?;
                return Ok(Header {
                    format,
                    elements: draft.elements,
                    body_start: pos,
                    lines: number,
                });
            }
        }
    }
}

/// The header as far as it has been read.
#[derive(Default)]
struct Draft {
    format: Option<Format>,
    elements: Vec<Element>,
}

impl Draft {
    /// Takes header line `number` (trimmed); `Ok(true)` at `end_header`.
    fn line(&mut self, number: usize, line: &str) -> Result<bool, HeaderProblem> {
        if number == 1 {
            return if line == "ply" {
                Ok(false)
            } else {
                Err(HeaderProblem::NotPly(line.to_string()))
            };
        }
        let words: Vec<&str> = line.split_ascii_whitespace().collect();
        match words.as_slice() {
            [] | ["comment", ..] | ["obj_info", ..] => {}
            ["format", name, version] => self.format = Some(parse_format(name, version)?),
            ["element", name, count] => self.elements.push(Element {
                name: name.to_string(),
                count: count.parse().map_err(|_| HeaderProblem::BadCount {
                    element: name.to_string(),
                    text: count.to_string(),
                })?,
                properties: Vec::new(),
                line: number,
            }),
            ["property", rest @ ..] => {
                let property = parse_property(rest)?;
                self.elements
                    .last_mut()
                    .ok_or(HeaderProblem::PropertyBeforeElement)?
                    .properties
                    .push(property);
            }
            ["end_header"] => return Ok(true),
            _ => return Err(HeaderProblem::NotHeaderLine(line.to_string())),
        }
        Ok(false)
    }
}

fn parse_format(name: &str, version: &str) -> Result<Format, HeaderProblem> {
    // PLY has only ever had version 1.0; another number means a format we do not know.
    if version != "1.0" {
        return Err(HeaderProblem::UnsupportedVersion(version.to_string()));
    }
    match name {
        "ascii" => Ok(Format::Ascii),
        "binary_little_endian" => Ok(Format::Binary(Endian::Little)),
        "binary_big_endian" => Ok(Format::Binary(Endian::Big)),
        _ => Err(HeaderProblem::UnknownFormat(name.to_string())),
    }
}

fn parse_property(words: &[&str]) -> Result<Property, HeaderProblem> {
    let scalar =
        |t: &str| Scalar::from_name(t).ok_or_else(|| HeaderProblem::UnknownType(t.to_string()));
    let (kind, name) = match words {
        ["list", count, item, name] => (
            Kind::List {
                count: scalar(count)?,
                item: scalar(item)?,
            },
            name,
        ),
        [ty, name] => (Kind::Scalar(scalar(ty)?), name),
        _ => {
            return Err(HeaderProblem::MalformedProperty(format!(
                "property {}",
                words.join(" ")
            )));
        }
    };
    Ok(Property {
        name: name.to_string(),
        kind,
    })
}

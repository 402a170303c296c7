//! Reading a PLY body item by item, ASCII or binary, with the place of every failure.

use std::fmt;

use super::header::{Element, Format, Header, Kind, Property};
use super::{Endian, Scalar};

/// A place in the file, for messages: a byte offset from the start of the file (binary
/// bodies) or a 1-based line of the file (ASCII bodies).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Place {
    /// A 0-based byte offset.
    Byte(usize),
    /// A 1-based line.
    Line(usize),
}

impl fmt::Display for Place {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Place::Byte(o) => write!(f, "byte {o}"),
            Place::Line(l) => write!(f, "line {l}"),
        }
    }
}

/// An element whose declared count the rest of the body cannot hold.
#[derive(Clone, Debug, PartialEq)]
pub struct RoomError {
    /// The fewest bytes one item takes (`Element::min_size`).
    pub min_size: usize,
    /// The bytes left in the body where the element starts.
    pub left: usize,
}

/// What went wrong inside the body.
#[derive(Clone, Debug, PartialEq)]
pub enum BodyProblem {
    /// The body ends before the value.
    Truncated,
    /// An ASCII value (given) is not a number.
    NotANumber(String),
    /// An ASCII list count (given) is not a number.
    CountNotANumber(String),
    /// A list count that is negative, fractional, or longer than the whole body.
    BadListLength(f64),
}

/// A body error: which value of which item, where, and what is wrong.
#[derive(Clone, Debug, PartialEq)]
pub struct BodyError {
    /// The element's name.
    pub element: String,
    /// The element's declared count.
    pub declared: u64,
    /// The 0-based item being read: also how many complete items the body held.
    pub item: u64,
    /// The property being read.
    pub property: String,
    /// Where that property starts (binary); in ASCII the line of the last token read
    /// before it.
    pub property_at: Place,
    /// Where the reader stood when it failed: in binary the scalar that did not fit,
    /// or the byte after a bad list count; in ASCII the line of the last token read.
    pub at: Place,
    /// What is wrong.
    pub problem: BodyProblem,
}

impl BodyError {
    /// "3 vertices declared but the file holds only 2", or the same for another element.
    pub fn shortfall(&self) -> String {
        if self.element == "vertex" {
            format!(
                "{} vertices declared but the file holds only {}",
                self.declared, self.item
            )
        } else {
            format!(
                "element '{}' declares {} items but the file holds only {}",
                self.element, self.declared, self.item
            )
        }
    }

    /// The problem in words, without its place.
    pub fn message(&self) -> String {
        let what = format!(
            "property '{}' of {} {}",
            self.property, self.element, self.item
        );
        match &self.problem {
            BodyProblem::Truncated => self.shortfall(),
            BodyProblem::NotANumber(t) => format!("{what} is not a number: '{t}'"),
            BodyProblem::CountNotANumber(t) => {
                format!("the count of {what} is not a number: '{t}'")
            }
            BodyProblem::BadListLength(n) => {
                format!("the count of {what} is not a valid list length: {n}")
            }
        }
    }
}

/// One item's values, reused from item to item so that a body of millions of items
/// allocates once.
#[derive(Clone, Debug)]
pub struct Record {
    /// Per property: a scalar's value, or a list's length.
    pub values: Vec<f64>,
    /// Per property: the items of a list the caller keeps (empty otherwise).
    pub lists: Vec<Vec<f64>>,
    keep: Vec<bool>,
    /// Where the item starts: its first byte, or the line of its first token.
    pub start: Place,
    /// Where it ends: the byte after it, or the line of its last token.
    pub end: Place,
}

impl Record {
    /// A record for items of `el`, keeping the items of the lists `keep` picks (the
    /// others are skipped without decoding).
    pub fn new(el: &Element, keep: impl Fn(&Property) -> bool) -> Record {
        let n = el.properties.len();
        Record {
            values: vec![0.0; n],
            lists: vec![Vec::new(); n],
            keep: el.properties.iter().map(keep).collect(),
            start: Place::Byte(0),
            end: Place::Byte(0),
        }
    }

    /// The value of property `i`, NaN when the element has no such property.
    pub fn value(&self, i: Option<usize>) -> f64 {
        i.and_then(|i| self.values.get(i))
            .copied()
            .unwrap_or(f64::NAN)
    }

    /// The kept items of list property `i` (empty when there is none).
    pub fn list(&self, i: Option<usize>) -> &[f64] {
        i.and_then(|i| self.lists.get(i)).map_or(&[], Vec::as_slice)
    }
}

/// A cursor over the body: elements are read or skipped in file order.
#[derive(Clone, Debug)]
pub struct Body<'a> {
    /// The whole file, so that offsets count from its start.
    bytes: &'a [u8],
    body_start: usize,
    /// The next unread byte.
    pos: usize,
    format: Format,
    /// ASCII: the line `pos` is on.
    line: usize,
    /// ASCII: the line of the last token read (where a premature end is reported).
    last_line: usize,
}

impl<'a> Body<'a> {
    /// A cursor at the start of the body of `bytes`, whose header is `header`.
    pub fn new(bytes: &'a [u8], header: &Header) -> Body<'a> {
        let body_start = header.body_start.min(bytes.len());
        Body {
            bytes,
            body_start,
            pos: body_start,
            format: header.format,
            line: header.lines + 1,
            last_line: header.lines,
        }
    }

    /// Where the cursor is: the next byte, or the line of the last token read.
    pub fn place(&self) -> Place {
        match self.format {
            Format::Binary(_) => Place::Byte(self.pos),
            Format::Ascii => Place::Line(self.last_line),
        }
    }

    /// The unread bytes.
    pub fn remaining(&self) -> usize {
        self.bytes.len().saturating_sub(self.pos)
    }

    /// Checks that the rest of the body can hold `el`'s declared items, each at least
    /// `el.min_size` bytes. Callers call it before they reserve memory for the items,
    /// so a corrupt count fails here, at once; an element without properties takes no
    /// bytes whatever its count.
    pub fn check_room(&self, el: &Element) -> Result<(), RoomError> {
        let min_size = el.min_size(self.format);
        let left = self.remaining();
        // In ASCII the last value of the body needs no separator after it.
        let room = match self.format {
            Format::Ascii => left as u64 + 1,
            Format::Binary(_) => left as u64,
        };
        match el.count.checked_mul(min_size as u64) {
            Some(need) if need <= room => Ok(()),
            _ => Err(RoomError { min_size, left }),
        }
    }

    /// The error that reading `el` from here ends with, found by skipping (which
    /// allocates nothing and stops where the body runs out); `None` if it fits. For
    /// callers that word a failed `check_room` as "declared N but the file holds k".
    pub fn locate_end(&self, el: &Element) -> Option<Box<BodyError>> {
        self.clone().skip(el).err()
    }

    /// Skips every item of `el`, decoding only list counts.
    pub fn skip(&mut self, el: &Element) -> Result<(), Box<BodyError>> {
        let Some(first) = el.properties.first() else {
            return Ok(()); // No properties: no bytes, however large the count.
        };
        if let (Format::Binary(_), Some(size)) = (self.format, el.fixed_size()) {
            let held = (self.remaining() / size.max(1)) as u64;
            if el.count > held {
                let at = self.place();
                return Err(self.error(el, held, first, at, BodyProblem::Truncated));
            }
            // `count <= held`, so the product is at most the body's length.
            self.pos += el.count as usize * size;
            return Ok(());
        }
        // Every item takes at least one byte or token or fails, so this loop ends
        // within the body whatever the count.
        for item in 0..el.count {
            for p in &el.properties {
                let at = self.place();
                self.skip_property(p)
                    .map_err(|problem| self.error(el, item, p, at, problem))?;
            }
        }
        Ok(())
    }

    /// Reads item `item` of `el` into `rec`.
    pub fn read(
        &mut self,
        el: &Element,
        item: u64,
        rec: &mut Record,
    ) -> Result<(), Box<BodyError>> {
        rec.start = self.start_place();
        for (i, p) in el.properties.iter().enumerate() {
            let at = self.place();
            let keep = rec.keep.get(i).copied().unwrap_or(false);
            let value = match p.kind {
                Kind::Scalar(s) => self.value(s),
                Kind::List { count, item } => {
                    self.read_list(count, item, rec.lists.get_mut(i).filter(|_| keep))
                }
            };
            match value {
                Ok(v) => {
                    if let Some(slot) = rec.values.get_mut(i) {
                        *slot = v;
                    }
                }
                Err(problem) => return Err(self.error(el, item, p, at, problem)),
            }
        }
        rec.end = self.place();
        Ok(())
    }

    fn error(
        &self,
        el: &Element,
        item: u64,
        p: &Property,
        property_at: Place,
        problem: BodyProblem,
    ) -> Box<BodyError> {
        Box::new(BodyError {
            element: el.name.clone(),
            declared: el.count,
            item,
            property: p.name.clone(),
            property_at,
            at: self.place(),
            problem,
        })
    }

    /// Where the next item starts: its first byte, or the line of its first token.
    fn start_place(&mut self) -> Place {
        match self.format {
            Format::Binary(_) => Place::Byte(self.pos),
            Format::Ascii => {
                self.skip_space();
                Place::Line(self.line)
            }
        }
    }

    fn skip_property(&mut self, p: &Property) -> Result<(), BodyProblem> {
        match p.kind {
            Kind::Scalar(s) => self.skip_values(1, s),
            Kind::List { count, item } => {
                let n = self.list_len(count, item)?;
                self.skip_values(n, item)
            }
        }
    }

    /// A list's length, then its items into `out` (or skipped when `out` is `None`).
    fn read_list(
        &mut self,
        count: Scalar,
        item: Scalar,
        out: Option<&mut Vec<f64>>,
    ) -> Result<f64, BodyProblem> {
        let n = self.list_len(count, item)?;
        match out {
            None => self.skip_values(n, item)?,
            Some(out) => {
                out.clear();
                // Whole-body bounded (`list_len`), so this reserves at most 8 bytes per
                // body byte.
                out.reserve(n);
                for _ in 0..n {
                    out.push(self.value(item)?);
                }
            }
        }
        Ok(n as f64)
    }

    /// A list count: a whole number, no larger than the whole body could hold items.
    /// A longer list is a corrupt count, not a cut-short file, and is refused before
    /// anything is read or reserved for it.
    fn list_len(&mut self, count: Scalar, item: Scalar) -> Result<usize, BodyProblem> {
        let n = self.value(count).map_err(|p| match p {
            BodyProblem::NotANumber(t) => BodyProblem::CountNotANumber(t),
            other => other,
        })?;
        let per_item = match self.format {
            Format::Ascii => 1,
            Format::Binary(_) => item.size(),
        };
        let most = (self.bytes.len() - self.body_start) / per_item;
        if n >= 0.0 && n.fract() == 0.0 && n <= most as f64 {
            Ok(n as usize)
        } else {
            Err(BodyProblem::BadListLength(n))
        }
    }

    /// One value.
    fn value(&mut self, s: Scalar) -> Result<f64, BodyProblem> {
        match self.format {
            Format::Binary(endian) => self.binary_value(s, endian),
            Format::Ascii => {
                let token = self.token().ok_or(BodyProblem::Truncated)?;
                let text = String::from_utf8_lossy(token);
                text.parse::<f64>()
                    .map_err(|_| BodyProblem::NotANumber(text.into_owned()))
            }
        }
    }

    fn binary_value(&mut self, s: Scalar, endian: Endian) -> Result<f64, BodyProblem> {
        let n = s.size();
        let b = self
            .bytes
            .get(self.pos..)
            .and_then(|r| r.get(..n))
            .ok_or(BodyProblem::Truncated)?;
        self.pos += n;
        Ok(s.decode(b, endian))
    }

    /// Skips `n` values of type `s` without decoding them. In binary, when they do not
    /// all fit, the cursor stops at the first that does not, where the error points.
    fn skip_values(&mut self, n: usize, s: Scalar) -> Result<(), BodyProblem> {
        if let Format::Binary(_) = self.format {
            let size = s.size();
            let fit = self.remaining() / size;
            if n > fit {
                self.pos += fit * size;
                return Err(BodyProblem::Truncated);
            }
            self.pos += n * size;
            return Ok(());
        }
        for _ in 0..n {
            self.token().ok_or(BodyProblem::Truncated)?;
        }
        Ok(())
    }

    /// The next whitespace-separated ASCII token, `None` at the end of the body.
    fn token(&mut self) -> Option<&'a [u8]> {
        self.skip_space();
        let rest = self.bytes.get(self.pos..).filter(|r| !r.is_empty())?;
        let len = rest
            .iter()
            .position(u8::is_ascii_whitespace)
            .unwrap_or(rest.len());
        self.pos += len;
        self.last_line = self.line;
        rest.get(..len)
    }

    fn skip_space(&mut self) {
        while let Some(&b) = self.bytes.get(self.pos) {
            if !b.is_ascii_whitespace() {
                break;
            }
            if b == b'\n' {
                self.line += 1;
            }
            self.pos += 1;
        }
    }
}

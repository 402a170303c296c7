//! Points in a PLY `vertex` element: which properties hold the position, the normal
//! and the colour. The dense-cloud and point-cloud readers share it, so both take the
//! same names.

use super::body::Record;
use super::header::{Element, Header, Kind};

/// The index of the first property of `el` named one of `names` (aliases, preferred
/// first), if it is a scalar; an error if it is a list.
pub fn scalar_index(el: &Element, names: &[&str]) -> Result<Option<usize>, String> {
    let Some(i) = names
        .iter()
        .find_map(|n| el.properties.iter().position(|p| p.name == *n))
    else {
        return Ok(None);
    };
    match el.properties.get(i).map(|p| p.kind) {
        Some(Kind::Scalar(_)) => Ok(Some(i)),
        _ => Err(format!(
            "{} property '{}' is a list",
            el.name,
            names.first().unwrap_or(&"")
        )),
    }
}

/// Names of the three position, normal and colour properties, aliases preferred first.
const POSITION: [&[&str]; 3] = [&["x"], &["y"], &["z"]];
const NORMAL: [&[&str]; 3] = [&["nx"], &["ny"], &["nz"]];
const COLOR: [&[&str]; 3] = [
    &["red", "diffuse_red", "r"],
    &["green", "diffuse_green", "g"],
    &["blue", "diffuse_blue", "b"],
];

/// Where a point's values sit among the properties of the (first) `vertex` element.
#[derive(Clone, Debug, PartialEq)]
pub struct PointLayout {
    /// Index of the vertex element among the header's elements.
    pub element: usize,
    position: [usize; 3],
    normal: Option<[usize; 3]>,
    color: Option<[usize; 3]>,
    /// Whether each colour is a float (0–1) rather than an integer (0–255).
    color_is_float: [bool; 3],
}

impl PointLayout {
    /// Finds the vertex element and its `x y z`, and `nx ny nz` and `red green blue`
    /// (or `diffuse_red`…, or `r g b`) if it has all three of them; the message says
    /// what is missing.
    pub fn find(header: &Header) -> Result<PointLayout, String> {
        let element = header
            .elements
            .iter()
            .position(|e| e.name == "vertex")
            .ok_or("the PLY file has no 'vertex' element")?;
        let vertex = &header.elements[element];
        let position = group(vertex, POSITION, "position")?
            .ok_or("the vertex element has no x y z properties")?;
        let normal = group(vertex, NORMAL, "normal")?;
        let color = group(vertex, COLOR, "colour")?;
        let is_float = |i: usize| matches!(vertex.properties.get(i).map(|p| p.kind), Some(Kind::Scalar(s)) if s.is_float());
        Ok(PointLayout {
            element,
            position,
            normal,
            color,
            color_is_float: color.map_or([false; 3], |c| c.map(is_float)),
        })
    }

    /// Whether the points have normals.
    pub fn has_normals(&self) -> bool {
        self.normal.is_some()
    }

    /// Whether the points have colours.
    pub fn has_colors(&self) -> bool {
        self.color.is_some()
    }

    /// The position in a vertex record.
    pub fn position(&self, r: &Record) -> [f64; 3] {
        self.position.map(|i| r.value(Some(i)))
    }

    /// The normal in a vertex record, if the points have normals.
    pub fn normal(&self, r: &Record) -> Option<[f64; 3]> {
        self.normal.map(|n| n.map(|i| r.value(Some(i))))
    }

    /// The colour in a vertex record, if the points have colours: integer colours are
    /// taken as 0–255 and float colours as 0–1, both clamped.
    pub fn color(&self, r: &Record) -> Option<[u8; 3]> {
        let c = self.color?;
        let f = self.color_is_float;
        Some([0, 1, 2].map(|k| to_u8(r.value(Some(c[k])), f[k])))
    }
}

/// The three properties of a group, or none of them; only some is an error.
fn group(el: &Element, names: [&[&str]; 3], what: &str) -> Result<Option<[usize; 3]>, String> {
    let found = [
        scalar_index(el, names[0])?,
        scalar_index(el, names[1])?,
        scalar_index(el, names[2])?,
    ];
    match found {
        [Some(a), Some(b), Some(c)] => Ok(Some([a, b, c])),
        [None, None, None] => Ok(None),
        _ => Err(format!(
            "the {} element has only some of its {what} properties ({} {} {})",
            el.name, names[0][0], names[1][0], names[2][0]
        )),
    }
}

fn to_u8(v: f64, is_float: bool) -> u8 {
    let v = if is_float { (v * 255.0).round() } else { v };
    // NaN becomes 0, as `as` does.
    v.clamp(0.0, 255.0) as u8
}

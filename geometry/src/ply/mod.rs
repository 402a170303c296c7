//! The one PLY parser of the project: dragflow-nodes' mesh reader, dense-cloud reader
//! (COLMAP's `fused.ply`) and point-cloud artifact reader all parse through it, so they
//! accept the same files (their agreement is tested there, in `ply_readers`).
//!
//! It takes any PLY 1.0 file: LF or CRLF header lines, comments and `obj_info`, elements
//! in any order, ASCII, binary little-endian or binary big-endian bodies, scalar and
//! list properties of every PLY type. Callers walk the elements in file order with a
//! [`Body`], reading the ones they need into a [`Record`] and skipping the others.
//!
//! Nothing a file declares is trusted: before a caller reserves memory for an element,
//! [`Body::check_room`] compares its count with what the rest of the body can hold, and
//! a list longer than the whole body is refused before it is read, so a corrupt count
//! (2^60 vertices) fails at once instead of allocating or looping.
//!
//! Errors are values ([`HeaderError`], [`RoomError`], [`BodyError`]) that say what and
//! where, in header lines, ASCII body lines or byte offsets; each caller words them the
//! way its own messages (and the bad-input corpus) have always read.

mod body;
mod header;
mod points;

pub use body::{Body, BodyError, BodyProblem, Place, Record, RoomError};
pub use header::{Element, Format, Header, HeaderError, HeaderProblem, Kind};
pub use points::{PointLayout, scalar_index};

/// A PLY scalar type.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Scalar {
    /// `char` / `int8`.
    I8,
    /// `uchar` / `uint8`.
    U8,
    /// `short` / `int16`.
    I16,
    /// `ushort` / `uint16`.
    U16,
    /// `int` / `int32`.
    I32,
    /// `uint` / `uint32`.
    U32,
    /// `float` / `float32`.
    F32,
    /// `double` / `float64`.
    F64,
}

impl Scalar {
    /// The type named `name` in a PLY header (both spellings).
    pub fn from_name(name: &str) -> Option<Self> {
        Some(match name {
            "char" | "int8" => Scalar::I8,
            "uchar" | "uint8" => Scalar::U8,
            "short" | "int16" => Scalar::I16,
            "ushort" | "uint16" => Scalar::U16,
            "int" | "int32" => Scalar::I32,
            "uint" | "uint32" => Scalar::U32,
            "float" | "float32" => Scalar::F32,
            "double" | "float64" => Scalar::F64,
            _ => return None,
        })
    }

    /// Bytes of one value.
    pub fn size(self) -> usize {
        match self {
            Scalar::I8 | Scalar::U8 => 1,
            Scalar::I16 | Scalar::U16 => 2,
            Scalar::I32 | Scalar::U32 | Scalar::F32 => 4,
            Scalar::F64 => 8,
        }
    }

    /// Whether the type is floating point.
    pub fn is_float(self) -> bool {
        matches!(self, Scalar::F32 | Scalar::F64)
    }

    /// Decodes the first `self.size()` bytes of `b` (missing bytes read as zero; the
    /// body reader never passes fewer).
    pub fn decode(self, b: &[u8], endian: Endian) -> f64 {
        fn arr<const N: usize>(b: &[u8], endian: Endian) -> [u8; N] {
            let mut a = [0u8; N];
            for (dst, src) in a.iter_mut().zip(b) {
                *dst = *src;
            }
            if endian == Endian::Big {
                a.reverse();
            }
            a
        }
        match self {
            Scalar::I8 => f64::from(i8::from_le_bytes(arr(b, endian))),
            Scalar::U8 => f64::from(u8::from_le_bytes(arr(b, endian))),
            Scalar::I16 => f64::from(i16::from_le_bytes(arr(b, endian))),
            Scalar::U16 => f64::from(u16::from_le_bytes(arr(b, endian))),
            Scalar::I32 => f64::from(i32::from_le_bytes(arr(b, endian))),
            Scalar::U32 => f64::from(u32::from_le_bytes(arr(b, endian))),
            Scalar::F32 => f64::from(f32::from_le_bytes(arr(b, endian))),
            Scalar::F64 => f64::from_le_bytes(arr(b, endian)),
        }
    }
}

/// Byte order of a binary PLY body.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Endian {
    /// `binary_little_endian`.
    Little,
    /// `binary_big_endian`.
    Big,
}

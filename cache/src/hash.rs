//! The blake3 hash type used to name objects and keys.

use std::fmt;
use std::io::Read;
use std::path::Path;
use std::str::FromStr;

use serde::{Deserialize, Deserializer, Serialize, Serializer};

use crate::{CacheError, Result};

/// Files at least this large are hashed with memory mapping on all cores
/// (what `b3sum` does); smaller ones are read in one go, which is cheaper.
const MMAP_THRESHOLD: u64 = 1 << 20;

/// A 32-byte blake3 hash, shown as 64 lowercase hex digits.
#[derive(Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct Hash(pub [u8; 32]);

impl Hash {
    /// The hex form.
    pub fn to_hex(&self) -> String {
        blake3::Hash::from_bytes(self.0).to_hex().to_string()
    }

    /// The first 12 hex digits, for display.
    pub fn short(&self) -> String {
        self.to_hex()[..12].to_string()
    }
}

impl From<blake3::Hash> for Hash {
    fn from(h: blake3::Hash) -> Self {
        Hash(*h.as_bytes())
    }
}

impl fmt::Display for Hash {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.to_hex())
    }
}

impl fmt::Debug for Hash {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "Hash({})", self.short())
    }
}

impl FromStr for Hash {
    type Err = CacheError;
    fn from_str(s: &str) -> Result<Self> {
        blake3::Hash::from_hex(s)
            .map(Hash::from)
            .map_err(|_| CacheError::BadHash(s.to_string()))
    }
}

impl Serialize for Hash {
    fn serialize<S: Serializer>(&self, s: S) -> std::result::Result<S::Ok, S::Error> {
        s.serialize_str(&self.to_hex())
    }
}

impl<'de> Deserialize<'de> for Hash {
    fn deserialize<D: Deserializer<'de>>(d: D) -> std::result::Result<Self, D::Error> {
        let s = String::deserialize(d)?;
        s.parse().map_err(serde::de::Error::custom)
    }
}

/// Hashes a byte slice.
pub fn hash_bytes(bytes: &[u8]) -> Hash {
    blake3::hash(bytes).into()
}

/// Hashes a file's content; large files are memory-mapped and hashed on all cores.
pub fn hash_file(path: &Path) -> Result<Hash> {
    let len = std::fs::metadata(path)
        .map_err(CacheError::io("reading metadata of", path))?
        .len();
    let mut hasher = blake3::Hasher::new();
    if len >= MMAP_THRESHOLD {
        hasher
            .update_mmap_rayon(path)
            .map_err(CacheError::io("hashing", path))?;
    } else {
        let mut f = std::fs::File::open(path).map_err(CacheError::io("opening", path))?;
        let mut buf = Vec::with_capacity(len as usize);
        f.read_to_end(&mut buf)
            .map_err(CacheError::io("reading", path))?;
        hasher.update(&buf);
    }
    Ok(hasher.finalize().into())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hex_round_trip() {
        let h = hash_bytes(b"dragflow");
        let back: Hash = h.to_hex().parse().unwrap();
        assert_eq!(h, back);
        assert_eq!(h.to_hex().len(), 64);
        assert!("xyz".parse::<Hash>().is_err());
    }

    #[test]
    fn file_hash_matches_bytes_hash_small_and_large() {
        let dir = tempfile::tempdir().unwrap();
        for size in [0usize, 10, (MMAP_THRESHOLD as usize) + 12345] {
            let data: Vec<u8> = (0..size).map(|i| (i * 31 % 251) as u8).collect();
            let p = dir.path().join(format!("f{size}"));
            std::fs::write(&p, &data).unwrap();
            assert_eq!(hash_file(&p).unwrap(), hash_bytes(&data));
        }
    }
}

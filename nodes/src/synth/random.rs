//! Seeded randomness shared by the simulator and the shape generators: uniform numbers
//! from a PCG stream, and stable per-item seeds, so that every image and shape has its
//! own stream and output does not depend on the order or number of threads.

use rand_core::Rng;
use rand_pcg::Pcg64Mcg;

/// A uniform number in [lo, hi).
pub fn uniform(rng: &mut Pcg64Mcg, lo: f64, hi: f64) -> f64 {
    let unit = (rng.next_u64() >> 11) as f64 / (1u64 << 53) as f64;
    lo + (hi - lo) * unit
}

/// A seed derived from a text that names the item (`"synth.drop/1/17/0"`): the first
/// eight bytes of its blake3 hash.
pub fn stable_seed(tag: &str) -> u64 {
    let h = blake3::hash(tag.as_bytes());
    let mut b = [0u8; 8];
    b.copy_from_slice(&h.as_bytes()[..8]);
    u64::from_le_bytes(b)
}

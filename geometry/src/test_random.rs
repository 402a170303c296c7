//! A seeded linear congruential generator for the unit tests (uniform and Box–Muller
//! normal draws), so that every test's synthetic data is reproducible without a
//! dependency and without one copy per module or crate (`dragflow-nodes` uses it through
//! the `test-util` feature).

use std::f64::consts::TAU;

/// Knuth's MMIX LCG; the top 53 bits of the state as a uniform number in (0, 1).
pub struct Lcg(pub u64);

impl Lcg {
    /// Uniform in (0, 1).
    pub fn uniform(&mut self) -> f64 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((self.0 >> 11) as f64 + 0.5) / (1u64 << 53) as f64
    }

    /// Standard normal (Box–Muller).
    pub fn gauss(&mut self) -> f64 {
        let (u, v) = (self.uniform(), self.uniform());
        (-2.0 * u.ln()).sqrt() * (TAU * v).cos()
    }
}

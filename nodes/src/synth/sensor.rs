//! The camera's optics and sensor after the scene: Gaussian blur (lens and focus), then
//! photon shot noise on the signal and read noise around the black level, quantised to
//! 8 bit with clipping, as METHOD.md §5 describes. A dark background therefore stays
//! mostly at the black level (0 by default) and compresses well.
//!
//! Everything here is plain Rust arithmetic in a fixed order, so the same seed gives the
//! same bytes on every machine (OpenCV's vectorised filters may differ in the last bit
//! between CPUs).

use rand_core::SeedableRng;
use rand_distr::{Distribution, StandardNormal};
use rand_pcg::Pcg64Mcg;
use rayon::prelude::*;
use serde::Deserialize;
use serde_json::json;

use dragflow_engine::{ParamSpec, ParamType};

/// Sensor and optics parameters (as in the pipeline file).
#[derive(Clone, Debug, Deserialize)]
pub struct SensorParams {
    /// σ of the Gaussian blur of the optics, px (0: none).
    pub blur_px: f64,
    /// Digital value of zero light.
    pub black_level_dn: f64,
    /// Digital value of a white (reflectance 1) surface at the exposure used.
    pub white_dn: f64,
    /// Read noise σ, DN.
    pub read_noise_dn: f64,
    /// Conversion gain, DN per photo-electron; sets the shot noise (σ² = gain · signal).
    pub gain_dn_per_e: f64,
}

/// Parameters of the sensor model, shared with the other simulator kinds.
pub fn sensor_param_specs() -> Vec<ParamSpec> {
    vec![
        ParamSpec::optional(
            "blur_px",
            ParamType::Float,
            json!(0.8),
            "σ of the optics' Gaussian blur",
        )
        .unit("px")
        .range(Some(0.0), Some(10.0)),
        ParamSpec::optional(
            "black_level_dn",
            ParamType::Float,
            json!(0.0),
            "digital value of no light",
        )
        .unit("DN")
        .range(Some(0.0), Some(255.0)),
        ParamSpec::optional(
            "white_dn",
            ParamType::Float,
            json!(235.0),
            "digital value of a white surface",
        )
        .unit("DN")
        .range(Some(1.0), Some(1000.0)),
        ParamSpec::optional(
            "read_noise_dn",
            ParamType::Float,
            json!(1.0),
            "read noise σ",
        )
        .unit("DN")
        .range(Some(0.0), Some(100.0)),
        ParamSpec::optional(
            "gain_dn_per_e",
            ParamType::Float,
            json!(0.03),
            "conversion gain; shot noise σ² = gain · signal",
        )
        .unit("DN/e⁻")
        .range(Some(0.0), Some(10.0)),
    ]
}

/// Rows of noise drawn from one random stream; streams are seeded per block so that the
/// parallel result does not depend on the number of threads.
const NOISE_BLOCK_ROWS: usize = 16;

/// A separable Gaussian blur with σ = `sigma` px, edge pixels repeated.
pub fn gaussian_blur(image: &mut [f32], width: usize, height: usize, sigma: f64) {
    if sigma <= 0.0 {
        return;
    }
    let radius = (3.5 * sigma).ceil() as isize;
    let mut kernel: Vec<f32> = (-radius..=radius)
        .map(|k| (-(k * k) as f64 / (2.0 * sigma * sigma)).exp() as f32)
        .collect();
    let total: f32 = kernel.iter().sum();
    kernel.iter_mut().for_each(|k| *k /= total);
    let clamp = |v: isize, n: usize| v.clamp(0, n as isize - 1) as usize;
    // Horizontal pass.
    let mut tmp = vec![0f32; image.len()];
    tmp.par_chunks_mut(width)
        .zip(image.par_chunks(width))
        .for_each(|(out, row)| {
            for (i, o) in out.iter_mut().enumerate() {
                let mut acc = 0f32;
                for (k, w) in kernel.iter().enumerate() {
                    acc += w * row[clamp(i as isize + k as isize - radius, width)];
                }
                *o = acc;
            }
        });
    // Vertical pass.
    image
        .par_chunks_mut(width)
        .enumerate()
        .for_each(|(j, out)| {
            for (i, o) in out.iter_mut().enumerate() {
                let mut acc = 0f32;
                for (k, w) in kernel.iter().enumerate() {
                    acc += w * tmp[clamp(j as isize + k as isize - radius, height) * width + i];
                }
                *o = acc;
            }
        });
}

impl SensorParams {
    /// Turns scene radiance (reflectance × illumination, 0..1) into the 8-bit image the
    /// camera writes. `seed` selects the noise; equal seeds give equal bytes.
    pub fn expose(
        &self,
        mut radiance: Vec<f32>,
        width: usize,
        height: usize,
        seed: u64,
    ) -> Vec<u8> {
        gaussian_blur(&mut radiance, width, height, self.blur_px);
        let mut out = vec![0u8; width * height];
        out.par_chunks_mut(width * NOISE_BLOCK_ROWS)
            .zip(radiance.par_chunks(width * NOISE_BLOCK_ROWS))
            .enumerate()
            .for_each(|(block, (out, rad))| {
                let mut rng = Pcg64Mcg::seed_from_u64(
                    seed ^ (block as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15),
                );
                for (o, &r) in out.iter_mut().zip(rad) {
                    let signal = (self.white_dn - self.black_level_dn) * f64::from(r.max(0.0));
                    let sigma = (self.gain_dn_per_e * signal
                        + self.read_noise_dn * self.read_noise_dn)
                        .sqrt();
                    let z: f64 = StandardNormal.sample(&mut rng);
                    let dn = self.black_level_dn + signal + sigma * z;
                    *o = dn.round().clamp(0.0, 255.0) as u8;
                }
            });
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sensor() -> SensorParams {
        SensorParams {
            blur_px: 0.0,
            black_level_dn: 0.0,
            white_dn: 250.0,
            read_noise_dn: 2.0,
            gain_dn_per_e: 0.1,
        }
    }

    #[test]
    fn noise_has_the_modelled_variance() {
        let (w, h) = (256, 256);
        let img = sensor().expose(vec![0.4; w * h], w, h, 7);
        let n = img.len() as f64;
        let mean = img.iter().map(|&v| f64::from(v)).sum::<f64>() / n;
        let var = img
            .iter()
            .map(|&v| (f64::from(v) - mean).powi(2))
            .sum::<f64>()
            / n;
        // signal 100 DN: σ² = 0.1 · 100 + 2² = 14, plus 1/12 from rounding.
        assert!((mean - 100.0).abs() < 0.1, "{mean}");
        assert!((var - 14.083).abs() < 0.5, "{var}");
        // Same seed, same bytes; other seed, other bytes.
        assert_eq!(img, sensor().expose(vec![0.4; w * h], w, h, 7));
        assert_ne!(img, sensor().expose(vec![0.4; w * h], w, h, 8));
    }

    #[test]
    fn black_stays_black_and_blur_keeps_the_mean() {
        let (w, h) = (64, 64);
        let img = sensor().expose(vec![0.0; w * h], w, h, 1);
        let zeros = img.iter().filter(|&&v| v == 0).count();
        assert!(zeros as f64 > 0.55 * (w * h) as f64, "{zeros}"); // read noise clips at 0
        let mut step: Vec<f32> = (0..w * h)
            .map(|k| if k % w < w / 2 { 0.0 } else { 1.0 })
            .collect();
        let before: f32 = step.iter().sum();
        gaussian_blur(&mut step, w, h, 1.5);
        let after: f32 = step.iter().sum();
        assert!((before - after).abs() < 1e-2 * before);
        assert!((step[w / 2] - 0.5).abs() < 0.2 && step[w / 2 - 1] < 0.5);
    }
}

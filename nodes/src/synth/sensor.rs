//! The camera's optics and sensor after the scene: Gaussian blur (lens and focus), then
//! photon shot noise on the signal and read noise around the black level, quantised to
//! 8 bit with clipping, as docs/method.md §5 describes. A dark background therefore stays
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
    /// One pixel's digital value for radiance `r`: signal, shot and read noise around
    /// the black level, rounded and clipped to 8 bit.
    fn pixel(&self, r: f32, rng: &mut Pcg64Mcg) -> u8 {
        let signal = (self.white_dn - self.black_level_dn) * f64::from(r.max(0.0));
        let sigma = (self.gain_dn_per_e * signal + self.read_noise_dn * self.read_noise_dn).sqrt();
        let z: f64 = StandardNormal.sample(rng);
        let dn = self.black_level_dn + signal + sigma * z;
        dn.round().clamp(0.0, 255.0) as u8
    }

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
                    *o = self.pixel(r, &mut rng);
                }
            });
        out
    }
}

/// A rectangle of scene radiance inside a larger, otherwise black image.
#[derive(Clone, Debug)]
pub struct RadianceRoi {
    /// Left column.
    pub x0: usize,
    /// Top row.
    pub y0: usize,
    /// Width, px.
    pub w: usize,
    /// Height, px.
    pub h: usize,
    /// Radiance row by row (`w` × `h`).
    pub data: Vec<f32>,
}

/// Digital values of a pixel that receives no light: `table[u]` for a uniform 16-bit
/// `u` has the distribution of round(black + read noise · z), clipped to 0..255.
fn dark_table(black: f64, read: f64) -> Vec<u8> {
    // cdf[k] = P(DN ≤ k); DN 255 takes everything above.
    let cdf: Vec<f64> = (0..256)
        .map(|k| {
            let upper = if k == 255 {
                f64::INFINITY
            } else {
                k as f64 + 0.5
            };
            if read > 0.0 {
                normal_cdf((upper - black) / read)
            } else if upper > black {
                1.0
            } else {
                0.0
            }
        })
        .collect();
    (0..65536u32)
        .map(|u| {
            let p = (f64::from(u) + 0.5) / 65536.0;
            cdf.iter().position(|&c| c >= p).unwrap_or(255) as u8
        })
        .collect()
}

/// Φ(x), the standard normal distribution function (Abramowitz–Stegun 7.1.26 via erf,
/// error < 1.5e-7: far below the 1/65536 resolution of the table it fills).
fn normal_cdf(x: f64) -> f64 {
    let z = x.abs() / std::f64::consts::SQRT_2;
    let t = 1.0 / (1.0 + 0.327_591_1 * z);
    let poly = t
        * (0.254_829_592
            + t * (-0.284_496_736
                + t * (1.421_413_741 + t * (-1.453_152_027 + t * 1.061_405_429))));
    let erf = 1.0 - poly * (-z * z).exp();
    if x >= 0.0 {
        0.5 * (1.0 + erf)
    } else {
        0.5 * (1.0 - erf)
    }
}

impl SensorParams {
    /// Like [`SensorParams::expose`] for a scene that is black outside `roi` (a particle
    /// on the black shaft): the optics blur is applied inside the rectangle (which must
    /// carry its own margin), pixels outside draw their dark value from a table, which
    /// has the same distribution as the full model at zero signal and is ~10× faster.
    pub fn expose_sparse(
        &self,
        roi: Option<&RadianceRoi>,
        width: usize,
        height: usize,
        seed: u64,
    ) -> Vec<u8> {
        let dark = dark_table(self.black_level_dn, self.read_noise_dn);
        let blurred = roi.map(|r| {
            let mut data = r.data.clone();
            gaussian_blur(&mut data, r.w, r.h, self.blur_px);
            data
        });
        let mut out = vec![0u8; width * height];
        out.par_chunks_mut(width * NOISE_BLOCK_ROWS)
            .enumerate()
            .for_each(|(block, out)| {
                let mut rng = Pcg64Mcg::seed_from_u64(
                    seed ^ (block as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15),
                );
                for (k, row) in out.chunks_mut(width).enumerate() {
                    let y = block * NOISE_BLOCK_ROWS + k;
                    for chunk in row.chunks_mut(4) {
                        let bits = rand_core::Rng::next_u64(&mut rng);
                        for (i, o) in chunk.iter_mut().enumerate() {
                            *o = dark[((bits >> (16 * i)) & 0xFFFF) as usize];
                        }
                    }
                    if let (Some(r), Some(data)) = (roi, blurred.as_ref())
                        && y >= r.y0
                        && y < r.y0 + r.h
                    {
                        let src = &data[(y - r.y0) * r.w..(y - r.y0 + 1) * r.w];
                        let end = (r.x0 + r.w).min(width);
                        for (o, &rad) in row[r.x0.min(width)..end].iter_mut().zip(src) {
                            *o = self.pixel(rad, &mut rng);
                        }
                    }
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
    fn sparse_exposure_matches_the_full_model() {
        let (w, h) = (200, 160);
        let s = SensorParams {
            blur_px: 0.0,
            black_level_dn: 1.5,
            white_dn: 250.0,
            read_noise_dn: 1.2,
            gain_dn_per_e: 0.1,
        };
        let roi = RadianceRoi {
            x0: 50,
            y0: 40,
            w: 60,
            h: 50,
            data: vec![0.4; 3000],
        };
        let img = s.expose_sparse(Some(&roi), w, h, 3);
        let mut full = vec![0f32; w * h];
        for y in 40..90 {
            for x in 50..110 {
                full[y * w + x] = 0.4;
            }
        }
        let reference = s.expose(full, w, h, 3);
        // The dark histogram and the signal statistics agree with the full model.
        let hist = |img: &[u8], inside: bool| {
            let mut hst = [0f64; 8];
            let mut n = 0.0;
            for (k, &v) in img.iter().enumerate() {
                let (x, y) = (k % w, k / w);
                let in_roi = (50..110).contains(&x) && (40..90).contains(&y);
                if in_roi == inside && v < 8 {
                    hst[v as usize] += 1.0;
                    n += 1.0;
                }
            }
            hst.map(|c| c / n)
        };
        let (a, b) = (hist(&img, false), hist(&reference, false));
        for k in 0..8 {
            assert!((a[k] - b[k]).abs() < 0.01, "DN {k}: {} vs {}", a[k], b[k]);
        }
        let mean = |img: &[u8]| {
            (40..90)
                .flat_map(|y| (50..110).map(move |x| (x, y)))
                .map(|(x, y)| f64::from(img[y * w + x]))
                .sum::<f64>()
                / 3000.0
        };
        assert!((mean(&img) - mean(&reference)).abs() < 0.3);
        assert_eq!(img, s.expose_sparse(Some(&roi), w, h, 3));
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

//! A binary image packed 64 pixels to a word, row-major (pixel (i, j) is bit
//! `j·width + i`): the silhouettes of a view bank and of a camera image.

/// A bit-packed binary image.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Mask {
    /// Columns.
    pub width: usize,
    /// Rows.
    pub height: usize,
    /// The bits, `words(width, height)` of them.
    pub bits: Vec<u64>,
}

/// Words that hold a `width` × `height` mask.
pub fn words(width: usize, height: usize) -> usize {
    (width * height).div_ceil(64)
}

impl Mask {
    /// An empty mask.
    pub fn new(width: usize, height: usize) -> Mask {
        Mask {
            width,
            height,
            bits: vec![0; words(width, height)],
        }
    }

    /// Whether pixel (i, j) is set (false outside).
    pub fn get(&self, i: usize, j: usize) -> bool {
        if i >= self.width || j >= self.height {
            return false;
        }
        let k = j * self.width + i;
        self.bits[k / 64] >> (k % 64) & 1 == 1
    }

    /// Sets pixel (i, j).
    pub fn set(&mut self, i: usize, j: usize) {
        let k = j * self.width + i;
        self.bits[k / 64] |= 1 << (k % 64);
    }

    /// Sets pixels `i0 .. i1` of row `j` (clipped to the mask).
    pub fn set_span(&mut self, j: usize, i0: usize, i1: usize) {
        for (w, ones) in span_words(self.width, self.height, j, i0, i1) {
            self.bits[w] |= ones;
        }
    }

    /// Set pixels among `i0 .. i1` of row `j` (the part inside the mask).
    pub fn count_span(&self, j: usize, i0: usize, i1: usize) -> u64 {
        span_words(self.width, self.height, j, i0, i1)
            .map(|(w, ones)| u64::from((self.bits[w] & ones).count_ones()))
            .sum()
    }

    /// Set pixels.
    pub fn count(&self) -> u64 {
        self.bits.iter().map(|w| u64::from(w.count_ones())).sum()
    }

    /// Pixels set in both masks (of the same size).
    pub fn and_count(&self, other: &Mask) -> u64 {
        self.bits
            .iter()
            .zip(&other.bits)
            .map(|(a, b)| u64::from((a & b).count_ones()))
            .sum()
    }

    /// Intersection over union with a mask of the same size (0 when both are empty).
    pub fn iou(&self, other: &Mask) -> f64 {
        let (mut inter, mut union) = (0u64, 0u64);
        for (a, b) in self.bits.iter().zip(&other.bits) {
            inter += u64::from((a & b).count_ones());
            union += u64::from((a | b).count_ones());
        }
        if union == 0 {
            0.0
        } else {
            inter as f64 / union as f64
        }
    }

    /// Calls `f(i, j)` for every set pixel, row by row (skipping empty words).
    pub fn for_each_set(&self, mut f: impl FnMut(usize, usize)) {
        for (w, &word) in self.bits.iter().enumerate() {
            let mut bits = word;
            while bits != 0 {
                let k = w * 64 + bits.trailing_zeros() as usize;
                f(k % self.width, k / self.width);
                bits &= bits - 1;
            }
        }
    }

    /// The first bit at or after `k` (and before `end`) that equals `value`, else `end`.
    fn next_bit(&self, mut k: usize, end: usize, value: bool) -> usize {
        while k < end {
            let (w, b) = (k / 64, k % 64);
            let word = if value { self.bits[w] } else { !self.bits[w] } >> b;
            if word != 0 {
                return (k + word.trailing_zeros() as usize).min(end);
            }
            k += 64 - b;
        }
        end
    }

    /// Calls `f(j, i0, i1)` for every run of set pixels `i0 .. i1` of row `j`, rows in
    /// order: a silhouette has a few runs per row, so whatever sums over its pixels
    /// in closed form per run costs the outline, not the area.
    pub fn for_each_run(&self, mut f: impl FnMut(usize, usize, usize)) {
        for j in 0..self.height {
            let (row, end) = (j * self.width, (j + 1) * self.width);
            let mut k = row;
            while k < end {
                let start = self.next_bit(k, end, true);
                if start == end {
                    break;
                }
                let stop = self.next_bit(start, end, false);
                f(j, start - row, stop - row);
                k = stop;
            }
        }
    }

    /// Centroid of the set pixels (pixel (i, j) at (i, j), as [`Moments`](super::descriptors::Moments)),
    /// without collecting them: the renderer's hot path needs only this.
    pub fn centroid(&self) -> Option<(f64, f64)> {
        let mut sums = RunSums::default();
        self.for_each_run(|j, i0, i1| sums.add(j, i0, i1));
        sums.centroid()
    }

    /// Bounding box of the set pixels: (x0, y0, x1, y1), the ends exclusive.
    pub fn bbox(&self) -> Option<(usize, usize, usize, usize)> {
        let mut b: Option<(usize, usize, usize, usize)> = None;
        self.for_each_run(|j, i0, i1| {
            let e = b.get_or_insert((i0, j, i1, j + 1));
            e.0 = e.0.min(i0);
            e.2 = e.2.max(i1);
            e.3 = j + 1;
        });
        b
    }

    /// Clears every pixel.
    pub fn clear(&mut self) {
        self.bits.iter_mut().for_each(|w| *w = 0);
    }

    /// One byte per pixel: 255 set, 0 not.
    pub fn to_gray(&self) -> Vec<u8> {
        let mut out = vec![0u8; self.width * self.height];
        for (k, px) in out.iter_mut().enumerate() {
            if self.bits[k / 64] >> (k % 64) & 1 == 1 {
                *px = 255;
            }
        }
        out
    }

    /// Little-endian bytes of the words.
    pub fn to_bytes(&self) -> Vec<u8> {
        self.bits.iter().flat_map(|w| w.to_le_bytes()).collect()
    }

    /// A mask from little-endian words (`bytes` must hold exactly `words(width, height)`).
    pub fn from_bytes(width: usize, height: usize, bytes: &[u8]) -> Option<Mask> {
        if bytes.len() != words(width, height) * 8 {
            return None;
        }
        let bits = bytes
            .chunks_exact(8)
            .map(|c| u64::from_le_bytes([c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7]]))
            .collect();
        Some(Mask {
            width,
            height,
            bits,
        })
    }
}

/// The words of a `width` × `height` mask holding pixels `i0 .. i1` of row `j` (clipped
/// to the mask), each with the bits of those pixels.
fn span_words(
    width: usize,
    height: usize,
    j: usize,
    i0: usize,
    i1: usize,
) -> impl Iterator<Item = (usize, u64)> {
    let i1 = i1.min(width);
    let (mut k, end) = if i0 < i1 && j < height {
        (j * width + i0, j * width + i1)
    } else {
        (0, 0)
    };
    std::iter::from_fn(move || {
        (k < end).then(|| {
            let (w, b) = (k / 64, k % 64);
            let n = (64 - b).min(end - k);
            k += n;
            let ones = if n == 64 {
                u64::MAX
            } else {
                ((1u64 << n) - 1) << b
            };
            (w, ones)
        })
    })
}

/// Pixel count and the sums of the pixels' i and j over disjoint runs of pixels, in
/// integers: however a set of pixels is cut into runs, the sums and so the centroid
/// come out the same to the last bit.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct RunSums {
    /// Pixels.
    pub count: u64,
    sum_i: u64,
    sum_j: u64,
}

impl RunSums {
    /// Adds the pixels `i0 .. i1` of row `j`.
    pub fn add(&mut self, j: usize, i0: usize, i1: usize) {
        let len = (i1 - i0) as u64;
        self.count += len;
        // Σ i over i0 .. i1: (i0 + i1 − 1) · len is even.
        self.sum_i += (i0 + i1 - 1) as u64 * len / 2;
        self.sum_j += j as u64 * len;
    }

    /// The centroid (pixel (i, j) at (i, j)), `None` without pixels.
    pub fn centroid(&self) -> Option<(f64, f64)> {
        (self.count > 0).then(|| {
            (
                self.sum_i as f64 / self.count as f64,
                self.sum_j as f64 / self.count as f64,
            )
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spans_set_exactly_the_pixels_asked_for() {
        let mut m = Mask::new(100, 7);
        m.set_span(3, 10, 90);
        m.set_span(6, 0, 200);
        m.set(0, 0);
        assert_eq!(m.count(), 80 + 100 + 1);
        assert!(m.get(10, 3) && m.get(89, 3) && !m.get(90, 3) && !m.get(9, 3));
        let back = Mask::from_bytes(100, 7, &m.to_bytes()).unwrap();
        assert_eq!(back, m);
        assert!(Mask::from_bytes(100, 8, &m.to_bytes()).is_none());
        let mut n = Mask::new(100, 7);
        n.set_span(3, 50, 100);
        assert_eq!(n.bbox(), Some((50, 3, 100, 4)));
        assert_eq!(m.and_count(&n), 40);
        assert!((m.iou(&n) - 40.0 / (181.0 + 10.0)).abs() < 1e-12);
    }

    #[test]
    fn runs_centroid_and_bbox_equal_the_pixel_by_pixel_answers() {
        use rand_core::{Rng, SeedableRng};
        let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(9);
        // Widths that do and do not divide into words, runs across word boundaries.
        for (w, h) in [(64, 5), (100, 9), (37, 13), (256, 4), (1, 3)] {
            let mut m = Mask::new(w, h);
            for _ in 0..20 {
                let j = (rng.next_u32() as usize) % h;
                let a = (rng.next_u32() as usize) % w;
                let b = a + (rng.next_u32() as usize) % (w - a + 1);
                m.set_span(j, a, b);
            }
            let mut from_runs = Mask::new(w, h);
            let mut last = (0, 0);
            m.for_each_run(|j, i0, i1| {
                assert!(i0 < i1 && i1 <= w && (j, i0) >= last);
                assert!(i1 == w || !m.get(i1, j), "run ends at a set pixel");
                assert!(i0 == 0 || !m.get(i0 - 1, j), "run starts after a set pixel");
                last = (j, i1);
                from_runs.set_span(j, i0, i1);
            });
            assert_eq!(from_runs, m);
            let (mut n, mut sx, mut sy) = (0.0, 0.0, 0.0);
            let mut bb: Option<(usize, usize, usize, usize)> = None;
            m.for_each_set(|i, j| {
                n += 1.0;
                sx += i as f64;
                sy += j as f64;
                let e = bb.get_or_insert((i, j, i + 1, j + 1));
                *e = (e.0.min(i), e.1.min(j), e.2.max(i + 1), e.3.max(j + 1));
            });
            assert_eq!(m.bbox(), bb);
            match m.centroid() {
                Some((cx, cy)) => {
                    assert!((cx - sx / n).abs() < 1e-12 && (cy - sy / n).abs() < 1e-12)
                }
                None => assert_eq!(n, 0.0),
            }
        }
    }
}

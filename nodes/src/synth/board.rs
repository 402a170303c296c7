//! The checkerboard target: geometry, reflectance, and the inner corners that the
//! calibration detects.
//!
//! Board coordinates (metres, on the board plane): inner corner (i, j) lies at
//! (i · s, j · s) for i < cols, j < rows, which is also the object-point convention of
//! the calibration. The squares extend one square beyond the inner corners on every
//! side; around them lies a white quiet zone of `margin` (OpenCV's detector needs it).

/// Reflectance of the white squares and the quiet zone.
pub const WHITE: f32 = 0.85;
/// Reflectance of the black squares.
pub const BLACK: f32 = 0.06;
/// Reflectance of the scene behind the board.
pub const BACKGROUND: f32 = 0.25;

/// A checkerboard with `cols` × `rows` inner corners.
#[derive(Clone, Copy, Debug)]
pub struct Board {
    /// Inner corners per row.
    pub cols: u32,
    /// Inner corners per column.
    pub rows: u32,
    /// Side of one square, m.
    pub square_m: f64,
    /// Width of the white quiet zone around the squares, m.
    pub margin_m: f64,
}

impl Board {
    /// Board-plane coordinates of the inner corners, row by row.
    pub fn inner_corners(&self) -> Vec<[f64; 2]> {
        (0..self.rows)
            .flat_map(|j| {
                (0..self.cols)
                    .map(move |i| [f64::from(i) * self.square_m, f64::from(j) * self.square_m])
            })
            .collect()
    }

    /// The extent of the printed board (squares and quiet zone): (x0, y0, x1, y1).
    pub fn outline(&self) -> [f64; 4] {
        let s = self.square_m;
        let m = self.margin_m;
        [
            -s - m,
            -s - m,
            f64::from(self.cols) * s + m,
            f64::from(self.rows) * s + m,
        ]
    }

    /// The centre of the board, in board coordinates.
    pub fn centre(&self) -> [f64; 2] {
        let s = self.square_m;
        [
            f64::from(self.cols - 1) * s / 2.0,
            f64::from(self.rows - 1) * s / 2.0,
        ]
    }

    /// Reflectance at a board point (`BACKGROUND` outside the board).
    pub fn reflectance(&self, x: f64, y: f64) -> f32 {
        let s = self.square_m;
        let a = (x / s).floor();
        let b = (y / s).floor();
        if a >= -1.0 && b >= -1.0 && a < f64::from(self.cols) && b < f64::from(self.rows) {
            // Square (-1, -1), at the first inner corner's upper left, is black.
            if (a + b) as i64 % 2 == 0 {
                BLACK
            } else {
                WHITE
            }
        } else {
            let [x0, y0, x1, y1] = self.outline();
            if x >= x0 && x < x1 && y >= y0 && y < y1 {
                WHITE
            } else {
                BACKGROUND
            }
        }
    }

    /// Whether the box [x0, x1] × [y0, y1] of board coordinates has one reflectance
    /// throughout, i.e. no square edge or outline edge crosses it.
    pub fn is_uniform(&self, x0: f64, y0: f64, x1: f64, y1: f64) -> bool {
        let s = self.square_m;
        let [ox0, oy0, ox1, oy1] = self.outline();
        let crosses = |lo: f64, hi: f64, edge: f64| lo < edge && hi >= edge;
        let (in_x, in_y) = (x1 >= ox0 && x0 < ox1, y1 >= oy0 && y0 < oy1);
        if !(in_x && in_y) {
            return true; // all background
        }
        if crosses(x0, x1, ox0)
            || crosses(x0, x1, ox1)
            || crosses(y0, y1, oy0)
            || crosses(y0, y1, oy1)
        {
            return false;
        }
        // Inside the outline: the square grid lines from -s to cols·s (resp. rows·s).
        let grid = |lo: f64, hi: f64, n: u32| {
            // Lines k·s with a < k <= b are crossed; those with -1 <= k <= n are edges.
            let (a, b) = ((lo / s).floor(), (hi / s).floor());
            a == b || a + 1.0 > f64::from(n) || b < -1.0
        };
        let squares_x = x1 >= -s && x0 < f64::from(self.cols) * s;
        let squares_y = y1 >= -s && y0 < f64::from(self.rows) * s;
        if !(squares_x && squares_y) {
            // In the quiet zone only, unless the box reaches into the squares.
            return true;
        }
        grid(x0, x1, self.cols) && grid(y0, y1, self.rows)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn board() -> Board {
        Board {
            cols: 9,
            rows: 6,
            square_m: 0.05,
            margin_m: 0.05,
        }
    }

    #[test]
    fn squares_alternate_around_the_first_inner_corner() {
        let b = board();
        let e = 1e-4;
        assert_eq!(b.reflectance(-e, -e), BLACK);
        assert_eq!(b.reflectance(e, -e), WHITE);
        assert_eq!(b.reflectance(-e, e), WHITE);
        assert_eq!(b.reflectance(e, e), BLACK);
        // Quiet zone and background.
        assert_eq!(b.reflectance(-0.07, 0.1), WHITE);
        assert_eq!(b.reflectance(-0.2, 0.1), BACKGROUND);
        assert_eq!(b.inner_corners().len(), 54);
        assert_eq!(b.inner_corners()[9], [0.0, 0.05]);
    }

    #[test]
    fn uniform_boxes_agree_with_sampling() {
        let b = board();
        // Sample many boxes; where is_uniform says yes, a dense sampling must agree.
        let mut checked = 0;
        for k in 0..4000 {
            let x0 = -0.15 + (k as f64 * 0.000137) % 0.7;
            let y0 = -0.15 + (k as f64 * 0.000311) % 0.5;
            let (x1, y1) = (x0 + 0.004, y0 + 0.003);
            if b.is_uniform(x0, y0, x1, y1) {
                let r = b.reflectance(x0, y0);
                for a in 0..=8 {
                    for c in 0..=8 {
                        let (x, y) = (
                            x0 + (x1 - x0) * a as f64 / 8.0,
                            y0 + (y1 - y0) * c as f64 / 8.0,
                        );
                        assert_eq!(b.reflectance(x, y), r, "box at {x0},{y0}");
                    }
                }
                checked += 1;
            }
        }
        assert!(checked > 1000);
    }
}

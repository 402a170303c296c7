//! Sparse sets of nodes of a regular lattice, held as runs of consecutive x per (y, z)
//! row: the adaptive levels of the Poisson cascade, whose nodes lie in a band around the
//! surface, cost memory in proportion to the band, not to the bounding box.
//!
//! Nodes are numbered in lattice order (x fastest, then y, then z), so a set's positions
//! `0 .. len` index the values stored for it. The set operations (dilation, erosion,
//! upsampling to the next finer lattice, intersection) work on the runs, row by row.

use rayon::prelude::*;

/// Marks a missing neighbour in [`Lattice::neighbours`].
pub const NONE: u32 = u32::MAX;

/// Nodes `x0 .. x1` of one row; the first of them has position `offset`.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Run {
    x0: u32,
    x1: u32,
    offset: u32,
}

/// A set of nodes of a lattice of `dims` nodes.
#[derive(Clone, Debug)]
pub struct Lattice {
    dims: [usize; 3],
    /// Runs of row `y + ny·z` are `runs[row_start[row] .. row_start[row + 1]]`.
    row_start: Vec<u32>,
    runs: Vec<Run>,
    len: usize,
}

/// Sorted, disjoint, non-adjacent intervals `[x0, x1)` of one row.
type Intervals = Vec<(u32, u32)>;

impl Lattice {
    /// The nodes of the box `lo .. hi` (exclusive) of a lattice of `dims` nodes.
    pub fn boxed(dims: [usize; 3], lo: [usize; 3], hi: [usize; 3]) -> Result<Lattice, String> {
        let hi = [0, 1, 2].map(|k| hi[k].min(dims[k]));
        Lattice::from_rows(dims, |y, z| {
            if (lo[1]..hi[1]).contains(&y) && (lo[2]..hi[2]).contains(&z) && lo[0] < hi[0] {
                vec![(lo[0] as u32, hi[0] as u32)]
            } else {
                Vec::new()
            }
        })
    }

    /// The corner nodes of the given cells (cell c has corners c .. c + 1 per axis).
    pub fn of_cells(dims: [usize; 3], cells: &[[u32; 3]]) -> Result<Lattice, String> {
        let [nx, ny, nz] = dims;
        let mut keyed: Vec<(u64, u32)> = cells
            .par_iter()
            .flat_map_iter(|c| {
                let [x, y, z] = c.map(|v| v as usize);
                (0..4usize).filter_map(move |d| {
                    let (yy, zz) = (y + (d & 1), z + (d >> 1));
                    (x + 1 < nx && yy < ny && zz < nz).then(|| ((yy + ny * zz) as u64, x as u32))
                })
            })
            .collect();
        keyed.par_sort_unstable();
        keyed.dedup();
        // Group by row; every cell adds nodes x and x + 1.
        let mut rows: Vec<(u64, Intervals)> = Vec::new();
        for (row, x) in keyed {
            match rows.last_mut() {
                Some((r, iv)) if *r == row => push_merged(iv, (x, x + 2)),
                _ => rows.push((row, vec![(x, x + 2)])),
            }
        }
        Lattice::from_sparse_rows(dims, rows)
    }

    /// Builds a set from a function giving each row's sorted, disjoint intervals.
    fn from_rows(
        dims: [usize; 3],
        row: impl Fn(usize, usize) -> Intervals + Sync,
    ) -> Result<Lattice, String> {
        let [_, ny, nz] = dims;
        let rows: Vec<Intervals> = (0..ny * nz)
            .into_par_iter()
            .map(|r| row(r % ny, r / ny))
            .collect();
        Lattice::assemble(dims, rows.iter().map(|v| v.as_slice()))
    }

    /// Builds a set from the non-empty rows, given in row order.
    fn from_sparse_rows(dims: [usize; 3], rows: Vec<(u64, Intervals)>) -> Result<Lattice, String> {
        let [_, ny, nz] = dims;
        let empty: Intervals = Vec::new();
        let mut it = rows.iter().peekable();
        let dense = (0..(ny * nz) as u64).map(|r| match it.peek() {
            Some((k, iv)) if *k == r => {
                it.next();
                iv.as_slice()
            }
            _ => empty.as_slice(),
        });
        Lattice::assemble(dims, dense)
    }

    fn assemble<'a>(
        dims: [usize; 3],
        rows: impl Iterator<Item = &'a [(u32, u32)]>,
    ) -> Result<Lattice, String> {
        let mut row_start = Vec::with_capacity(dims[1] * dims[2] + 1);
        let mut runs = Vec::new();
        let mut len: u64 = 0;
        for iv in rows {
            row_start.push(runs.len() as u32);
            for &(x0, x1) in iv {
                runs.push(Run {
                    x0,
                    x1,
                    offset: len as u32,
                });
                len += u64::from(x1 - x0);
            }
            if len >= u64::from(NONE) || runs.len() >= NONE as usize {
                return Err(format!(
                    "a level of more than {} nodes is too large",
                    NONE - 1
                ));
            }
        }
        row_start.push(runs.len() as u32);
        Ok(Lattice {
            dims,
            row_start,
            runs,
            len: len as usize,
        })
    }

    /// Nodes per axis of the lattice.
    pub fn dims(&self) -> [usize; 3] {
        self.dims
    }

    /// Number of nodes in the set.
    pub fn len(&self) -> usize {
        self.len
    }

    /// Whether the set is empty.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Bytes held by the set's tables.
    pub fn bytes(&self) -> usize {
        self.row_start.len() * 4 + self.runs.len() * std::mem::size_of::<Run>()
    }

    fn row_runs(&self, row: usize) -> &[Run] {
        &self.runs[self.row_start[row] as usize..self.row_start[row + 1] as usize]
    }

    fn intervals(&self, row: usize) -> impl Iterator<Item = (u32, u32)> + '_ {
        self.row_runs(row).iter().map(|r| (r.x0, r.x1))
    }

    /// The position of node (x, y, z), if it is in the set.
    pub fn find(&self, x: usize, y: usize, z: usize) -> Option<u32> {
        let [nx, ny, nz] = self.dims;
        if x >= nx || y >= ny || z >= nz {
            return None;
        }
        let runs = self.row_runs(y + ny * z);
        let i = runs.partition_point(|r| r.x1 as usize <= x);
        runs.get(i)
            .filter(|r| r.x0 as usize <= x)
            .map(|r| r.offset + (x as u32 - r.x0))
    }

    /// The nodes of row (y, z) in order, as (position, x).
    pub fn row(&self, y: usize, z: usize) -> impl Iterator<Item = (u32, u32)> + '_ {
        self.row_runs(y + self.dims[1] * z)
            .iter()
            .flat_map(|r| (r.x0..r.x1).map(move |x| (r.offset + (x - r.x0), x)))
    }

    /// Calls `f(first position, y, z, x0, x1)` for every run, rows in parallel.
    pub fn par_runs(&self, f: impl Fn(u32, usize, usize, u32, u32) + Sync) {
        let ny = self.dims[1];
        (0..self.row_start.len() - 1)
            .into_par_iter()
            .for_each(|row| {
                for r in self.row_runs(row) {
                    f(r.offset, row % ny, row / ny, r.x0, r.x1);
                }
            });
    }

    /// Maps every row to a list in parallel and concatenates the lists in row order.
    pub fn map_rows<T: Send>(&self, f: impl Fn(usize, usize) -> Vec<T> + Sync) -> Vec<T> {
        let ny = self.dims[1];
        let parts: Vec<Vec<T>> = (0..self.row_start.len() - 1)
            .into_par_iter()
            .map(|row| f(row % ny, row / ny))
            .collect();
        parts.into_iter().flatten().collect()
    }

    /// The six neighbours of every node (−x, +x, −y, +y, −z, +z), [`NONE`] where the
    /// neighbour is not in the set.
    pub fn neighbours(&self) -> Vec<[u32; 6]> {
        let [_, ny, nz] = self.dims;
        self.map_rows(|y, z| {
            let here = self.row_runs(y + ny * z);
            let other = |dy: isize, dz: isize| -> &[Run] {
                let (yy, zz) = (y as isize + dy, z as isize + dz);
                if yy < 0 || zz < 0 || yy as usize >= ny || zz as usize >= nz {
                    &[]
                } else {
                    self.row_runs(yy as usize + ny * zz as usize)
                }
            };
            let rows = [other(-1, 0), other(1, 0), other(0, -1), other(0, 1)];
            let mut cursors = [0usize; 4];
            let mut out = Vec::new();
            for r in here {
                for x in r.x0..r.x1 {
                    let pos = r.offset + (x - r.x0);
                    let mut n = [NONE; 6];
                    if x > r.x0 {
                        n[0] = pos - 1;
                    }
                    if x + 1 < r.x1 {
                        n[1] = pos + 1;
                    }
                    for (k, row) in rows.iter().enumerate() {
                        // x only grows along the row: each cursor walks its row once.
                        let c = &mut cursors[k];
                        while *c < row.len() && row[*c].x1 <= x {
                            *c += 1;
                        }
                        if let Some(o) = row.get(*c).filter(|o| o.x0 <= x) {
                            n[2 + k] = o.offset + (x - o.x0);
                        }
                    }
                    out.push(n);
                }
            }
            out
        })
    }

    /// For every node of `self`, whether it is in `other` (a set of the same lattice).
    pub fn members(&self, other: &Lattice) -> Vec<bool> {
        let ny = self.dims[1];
        self.map_rows(|y, z| {
            let theirs = other.row_runs(y + ny * z);
            let mut c = 0;
            let mut out = Vec::new();
            for r in self.row_runs(y + ny * z) {
                for x in r.x0..r.x1 {
                    while c < theirs.len() && theirs[c].x1 <= x {
                        c += 1;
                    }
                    out.push(theirs.get(c).is_some_and(|o| o.x0 <= x));
                }
            }
            out
        })
    }

    /// The nodes within `r` steps of the set along every axis (a cube of side 2r + 1
    /// around each node), clipped to the lattice.
    pub fn dilate(&self, r: usize) -> Result<Lattice, String> {
        let [nx, ny, nz] = self.dims;
        let r32 = r as u32;
        let along_x = Lattice::from_rows(self.dims, |y, z| {
            let mut iv = Vec::new();
            for (x0, x1) in self.intervals(y + ny * z) {
                push_merged(&mut iv, (x0.saturating_sub(r32), (x1 + r32).min(nx as u32)));
            }
            iv
        })?;
        let along_y = Lattice::from_rows(self.dims, |y, z| {
            let lo = y.saturating_sub(r);
            let hi = (y + r).min(ny - 1);
            union((lo..=hi).map(|yy| along_x.intervals(yy + ny * z)))
        })?;
        Lattice::from_rows(self.dims, |y, z| {
            let lo = z.saturating_sub(r);
            let hi = (z + r).min(nz - 1);
            union((lo..=hi).map(|zz| along_y.intervals(y + ny * zz)))
        })
    }

    /// The nodes whose cube of side 2r + 1 around them lies wholly in the set.
    pub fn erode(&self, r: usize) -> Result<Lattice, String> {
        let [_, ny, nz] = self.dims;
        let r32 = r as u32;
        let along_x = Lattice::from_rows(self.dims, |y, z| {
            self.intervals(y + ny * z)
                .filter(|(a, b)| b - a > 2 * r32)
                .map(|(a, b)| (a + r32, b - r32))
                .collect()
        })?;
        let all_rows = |rows: &mut dyn Iterator<Item = Option<usize>>, l: &Lattice| -> Intervals {
            let mut acc: Option<Intervals> = None;
            for row in rows {
                let Some(row) = row else {
                    return Vec::new();
                };
                let iv: Intervals = l.intervals(row).collect();
                acc = Some(match acc {
                    None => iv,
                    Some(a) => intersect(&a, &iv),
                });
            }
            acc.unwrap_or_default()
        };
        let along_y = Lattice::from_rows(self.dims, |y, z| {
            let mut rows = (0..=2 * r).map(|d| {
                (y + d)
                    .checked_sub(r)
                    .filter(|&yy| yy < ny)
                    .map(|yy| yy + ny * z)
            });
            all_rows(&mut rows, &along_x)
        })?;
        Lattice::from_rows(self.dims, |y, z| {
            let mut rows = (0..=2 * r).map(|d| {
                (z + d)
                    .checked_sub(r)
                    .filter(|&zz| zz < nz)
                    .map(|zz| y + ny * zz)
            });
            all_rows(&mut rows, &along_y)
        })
    }

    /// The lowest corners of the cells whose eight corners are all in the set.
    pub fn cells(&self) -> Result<Lattice, String> {
        let [_, ny, nz] = self.dims;
        Lattice::from_rows(self.dims, |y, z| {
            if y + 1 >= ny || z + 1 >= nz {
                return Vec::new();
            }
            let shrink = |row: usize| -> Intervals {
                self.intervals(row)
                    .filter(|(a, b)| b - a >= 2)
                    .map(|(a, b)| (a, b - 1))
                    .collect()
            };
            let a = intersect(&shrink(y + ny * z), &shrink(y + 1 + ny * z));
            let b = intersect(&shrink(y + ny * (z + 1)), &shrink(y + 1 + ny * (z + 1)));
            intersect(&a, &b)
        })
    }

    /// The nodes of the next finer lattice (`fine` nodes per axis, 2 (n − 1) + 1) that
    /// lie in the closed cells whose lowest corners are in the set: cell c covers fine
    /// nodes 2c .. 2c + 2 along each axis.
    pub fn upsample(&self, fine: [usize; 3]) -> Result<Lattice, String> {
        let [_, ny, nz] = self.dims;
        // Coarse rows covering fine row index v: v / 2, and v / 2 − 1 when v is even.
        let covering = |v: usize, n: usize| {
            let mut rows = vec![v / 2];
            if v.is_multiple_of(2) && v >= 2 {
                rows.push(v / 2 - 1);
            }
            rows.retain(|&r| r < n);
            rows
        };
        Lattice::from_rows(fine, |y, z| {
            let mut all = Vec::new();
            for cy in covering(y, ny) {
                for cz in covering(z, nz) {
                    for (a, b) in self.intervals(cy + ny * cz) {
                        let (lo, hi) = (2 * a, (2 * b + 1).min(fine[0] as u32));
                        if lo < hi {
                            all.push((lo, hi));
                        }
                    }
                }
            }
            union(std::iter::once(all.into_iter()))
        })
    }

    /// The nodes in both sets (of the same lattice).
    pub fn intersect(&self, other: &Lattice) -> Result<Lattice, String> {
        let ny = self.dims[1];
        Lattice::from_rows(self.dims, |y, z| {
            let row = y + ny * z;
            let a: Intervals = self.intervals(row).collect();
            let b: Intervals = other.intervals(row).collect();
            intersect(&a, &b)
        })
    }
}

/// The positions of the eight corners (corner c: bit 0 +x, bit 1 +y, bit 2 +z) of the
/// cell whose lowest corner is at `pos`, if all are in the set (`nb` from
/// [`Lattice::neighbours`]).
pub fn cube_corners(nb: &[[u32; 6]], pos: u32) -> Option<[u32; 8]> {
    let step = |p: u32, axis: usize| -> Option<u32> {
        let q = nb[p as usize][2 * axis + 1];
        (q != NONE).then_some(q)
    };
    let c1 = step(pos, 0)?;
    let c2 = step(pos, 1)?;
    let c3 = step(c2, 0)?;
    let c4 = step(pos, 2)?;
    let c5 = step(c4, 0)?;
    let c6 = step(c4, 1)?;
    let c7 = step(c6, 0)?;
    Some([pos, c1, c2, c3, c4, c5, c6, c7])
}

/// Appends an interval to sorted, merged intervals (its start at or after the last
/// start), merging when it touches the last one.
fn push_merged(iv: &mut Intervals, (a, b): (u32, u32)) {
    match iv.last_mut() {
        Some(last) if a <= last.1 => last.1 = last.1.max(b),
        _ => iv.push((a, b)),
    }
}

/// The union of several rows' intervals.
fn union<I: Iterator<Item = (u32, u32)>>(rows: impl Iterator<Item = I>) -> Intervals {
    let mut all: Intervals = rows.flatten().collect();
    all.sort_unstable();
    let mut out = Vec::with_capacity(all.len());
    for v in all {
        push_merged(&mut out, v);
    }
    out
}

/// The intersection of two sorted interval lists.
fn intersect(a: &[(u32, u32)], b: &[(u32, u32)]) -> Intervals {
    let (mut i, mut j) = (0, 0);
    let mut out = Vec::new();
    while i < a.len() && j < b.len() {
        let lo = a[i].0.max(b[j].0);
        let hi = a[i].1.min(b[j].1);
        if lo < hi {
            out.push((lo, hi));
        }
        if a[i].1 < b[j].1 {
            i += 1;
        } else {
            j += 1;
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::BTreeSet;

    type Set = BTreeSet<[usize; 3]>;

    fn nodes(l: &Lattice) -> Vec<[usize; 3]> {
        let [nx, ny, nz] = l.dims();
        let mut out = Vec::new();
        for z in 0..nz {
            for y in 0..ny {
                for x in 0..nx {
                    if l.find(x, y, z).is_some() {
                        out.push([x, y, z]);
                    }
                }
            }
        }
        out
    }

    fn cells() -> Vec<[u32; 3]> {
        vec![[1, 1, 1], [2, 1, 1], [6, 5, 2], [0, 7, 6], [7, 7, 7]]
    }

    fn brute_cells(dims: [usize; 3], cells: &[[u32; 3]]) -> Set {
        let mut s = Set::new();
        for c in cells {
            for d in 0..8 {
                let p = [0, 1, 2].map(|k| c[k] as usize + ((d >> k) & 1));
                if (0..3).all(|k| p[k] < dims[k]) {
                    s.insert(p);
                }
            }
        }
        s
    }

    #[test]
    fn positions_follow_lattice_order_and_find_inverts_them() {
        let dims = [9, 9, 9];
        let l = Lattice::of_cells(dims, &cells()).unwrap();
        let found = nodes(&l);
        let brute = brute_cells(dims, &cells());
        // Lattice order is z, then y, then x: sort the brute force the same way.
        let mut want: Vec<[usize; 3]> = brute.into_iter().collect();
        want.sort_by_key(|p| (p[2], p[1], p[0]));
        assert_eq!(found, want);
        for (i, p) in found.iter().enumerate() {
            assert_eq!(l.find(p[0], p[1], p[2]), Some(i as u32));
        }
        assert_eq!(l.len(), found.len());
    }

    #[test]
    fn dilation_cells_upsampling_and_intersection_match_brute_force() {
        let dims = [9, 10, 11];
        let l = Lattice::of_cells(dims, &cells()).unwrap();
        let set: Set = nodes(&l).into_iter().collect();
        let d = l.dilate(2).unwrap();
        let mut want = Set::new();
        for p in &set {
            for dz in -2i64..=2 {
                for dy in -2i64..=2 {
                    for dx in -2i64..=2 {
                        let q = [p[0] as i64 + dx, p[1] as i64 + dy, p[2] as i64 + dz];
                        if (0..3).all(|k| q[k] >= 0 && (q[k] as usize) < dims[k]) {
                            want.insert(q.map(|v| v as usize));
                        }
                    }
                }
            }
        }
        assert_eq!(nodes(&d).into_iter().collect::<Set>(), want);

        let e = d.erode(1).unwrap();
        let want_e: Set = want
            .iter()
            .filter(|p| {
                (0..27).all(|k| {
                    let q = [k % 3, (k / 3) % 3, k / 9];
                    let q = [0, 1, 2].map(|a| p[a] as i64 + q[a] as i64 - 1);
                    q.iter().all(|&v| v >= 0)
                        && d.find(q[0] as usize, q[1] as usize, q[2] as usize)
                            .is_some()
                })
            })
            .copied()
            .collect();
        assert_eq!(nodes(&e).into_iter().collect::<Set>(), want_e);

        let c = d.cells().unwrap();
        let want: Set = want
            .iter()
            .filter(|p| {
                (0..8).all(|k| {
                    let q = [0, 1, 2].map(|a| p[a] + ((k >> a) & 1));
                    d.find(q[0], q[1], q[2]).is_some()
                })
            })
            .copied()
            .collect();
        assert_eq!(nodes(&c).into_iter().collect::<Set>(), want);

        let fine = [17, 19, 21];
        let u = c.upsample(fine).unwrap();
        let want: Set = nodes(&c)
            .iter()
            .flat_map(|p| {
                (0..27).map(move |k| {
                    let d = [k % 3, (k / 3) % 3, k / 9];
                    [0, 1, 2].map(|a| 2 * p[a] + d[a])
                })
            })
            .filter(|q| (0..3).all(|a| q[a] < fine[a]))
            .collect();
        assert_eq!(nodes(&u).into_iter().collect::<Set>(), want);

        let b = Lattice::boxed(fine, [3, 2, 4], [12, 9, 15]).unwrap();
        let i = u.intersect(&b).unwrap();
        let want: Set = want
            .into_iter()
            .filter(|q| {
                (3..12).contains(&q[0]) && (2..9).contains(&q[1]) && (4..15).contains(&q[2])
            })
            .collect();
        assert_eq!(nodes(&i).into_iter().collect::<Set>(), want);
        let member = u.members(&i);
        for (k, p) in nodes(&u).iter().enumerate() {
            assert_eq!(member[k], want.contains(p));
        }
    }

    #[test]
    fn neighbours_are_the_adjacent_nodes_in_the_set() {
        let dims = [9, 9, 9];
        let l = Lattice::of_cells(dims, &cells())
            .unwrap()
            .dilate(1)
            .unwrap();
        let nb = l.neighbours();
        for (p, got) in nodes(&l).iter().zip(&nb) {
            for (k, &got) in got.iter().enumerate() {
                let (axis, step) = (k / 2, if k % 2 == 0 { -1i64 } else { 1 });
                let mut q = p.map(|v| v as i64);
                q[axis] += step;
                let want = if q
                    .iter()
                    .zip(dims)
                    .all(|(v, n)| *v >= 0 && (*v as usize) < n)
                {
                    l.find(q[0] as usize, q[1] as usize, q[2] as usize)
                } else {
                    None
                };
                assert_eq!(got, want.unwrap_or(NONE), "node {p:?} direction {k}");
            }
        }
    }
}

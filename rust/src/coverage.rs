//! `CoverageGrid`: the CoverCoords metric (docs/reference.md §8.1) — the number of distinct cells
//! `(floor(x / bin), floor(y / bin))` visited, equal to
//! `len(np.unique(np.floor(xy / bin), axis=0))`.

use std::collections::HashSet;
use std::hash::{BuildHasherDefault, Hasher};

use crate::core_err;
use crate::error::CoreResult;

/// Cells are keyed by one packed `u64`; a multiplicative hash is enough for grid coordinates and
/// several times faster than SipHash on this hot path.
#[derive(Default, Clone, Copy)]
pub struct CellHasher(u64);

impl Hasher for CellHasher {
    fn finish(&self) -> u64 {
        self.0
    }
    fn write(&mut self, bytes: &[u8]) {
        for &b in bytes {
            self.0 = (self.0.rotate_left(5) ^ b as u64).wrapping_mul(0x51_7C_C1_B7_27_22_0A_95);
        }
    }
    fn write_u64(&mut self, v: u64) {
        // Fibonacci hashing, then fold the high bits down (hashbrown uses the top 7 bits as tags).
        let h = v.wrapping_mul(0x9E37_79B9_7F4A_7C15);
        self.0 = h ^ (h >> 29);
    }
}

type CellSet = HashSet<u64, BuildHasherDefault<CellHasher>>;

/// Cell coordinates must fit in an i32 so that a cell packs into one u64 key without collisions.
const MAX_CELL: f64 = i32::MAX as f64;

/// `floor(v)` for |v| <= i32::MAX. Baseline x86-64 has no SSE4.1 `roundsd`, so `f64::floor`
/// is a libm call per coordinate; truncate-and-correct is branch-free and several times faster.
#[inline]
fn floor_i32(v: f64) -> i32 {
    let t = v as i64;
    (t - ((t as f64) > v) as i64) as i32
}

#[inline]
fn pack(cx: i32, cy: i32) -> u64 {
    ((cx as u32 as u64) << 32) | (cy as u32 as u64)
}

#[inline]
fn unpack(key: u64) -> (i32, i32) {
    ((key >> 32) as u32 as i32, key as u32 as i32)
}

/// Bounding box of a batch of cells, used as a dense bitmap when it is small enough.
struct BatchBox {
    min_x: i64,
    min_y: i64,
    width: usize,
    area: usize,
}

impl BatchBox {
    /// The box, or `None` when its bitmap would be much larger than the batch itself.
    fn around(cells: &[(i32, i32)]) -> Option<BatchBox> {
        let first = cells.first()?;
        let (mut lx, mut hx, mut ly, mut hy) = (first.0, first.0, first.1, first.1);
        for &(x, y) in cells {
            lx = lx.min(x);
            hx = hx.max(x);
            ly = ly.min(y);
            hy = hy.max(y);
        }
        let width = (hx as i64 - lx as i64 + 1) as u64;
        let height = (hy as i64 - ly as i64 + 1) as u64;
        let area = width.checked_mul(height)?;
        let limit = (64 * cells.len() as u64).max(1 << 16);
        (area <= limit).then_some(BatchBox {
            min_x: lx as i64,
            min_y: ly as i64,
            width: width as usize,
            area: area as usize,
        })
    }

    #[inline]
    fn bit(&self, cx: i32, cy: i32) -> usize {
        (cy as i64 - self.min_y) as usize * self.width + (cx as i64 - self.min_x) as usize
    }
}

#[derive(Clone)]
pub struct CoverageGrid {
    bin_size: f64,
    cells: CellSet,
}

impl CoverageGrid {
    pub fn new(bin_size: f64) -> CoreResult<Self> {
        if !(bin_size.is_finite() && bin_size > 0.0) {
            return core_err!("bin_size: must be a finite number > 0, got {bin_size}");
        }
        Ok(CoverageGrid {
            bin_size,
            cells: CellSet::default(),
        })
    }

    pub fn bin_size(&self) -> f64 {
        self.bin_size
    }

    fn cell_of(&self, x: f64, y: f64) -> CoreResult<(i32, i32)> {
        if !self.in_range(x, y) {
            return core_err!(
                "xy: point ({x}, {y}) is not finite or lies too far out for bin_size {} \
                 (cell indices must fit in 32 bits)",
                self.bin_size
            );
        }
        Ok(self.cell_in_range(x, y))
    }

    fn in_range(&self, x: f64, y: f64) -> bool {
        (x / self.bin_size).abs() <= MAX_CELL && (y / self.bin_size).abs() <= MAX_CELL
    }

    /// The cell of a point that passed [`Self::in_range`].
    fn cell_in_range(&self, x: f64, y: f64) -> (i32, i32) {
        (floor_i32(x / self.bin_size), floor_i32(y / self.bin_size))
    }

    /// Mark the cells of the points `xy` (row-major `[N, 2]`); returns how many cells were new.
    /// All points are validated before any is added, so a bad point leaves the grid unchanged.
    pub fn add(&mut self, xy: &[f64]) -> CoreResult<usize> {
        if xy.len() % 2 != 0 {
            return core_err!("xy: expected pairs of coordinates, got {} values", xy.len());
        }
        // A plain loop: collecting a fallible map into a Result measured ~2x slower per point (the error
        // type is larger than the cell, and the shunt adapter keeps the loop from being unrolled).
        let mut cells = Vec::with_capacity(xy.len() / 2);
        for p in xy.chunks_exact(2) {
            if !self.in_range(p[0], p[1]) {
                self.cell_of(p[0], p[1])?;
            }
            cells.push(self.cell_in_range(p[0], p[1]));
        }
        let before = self.cells.len();
        match BatchBox::around(&cells) {
            // Trajectories revisit the same few cells thousands of times: dedupe the batch in a
            // bitmap of its bounding box first, so only distinct cells reach the hash set.
            Some(bbox) => {
                let mut seen = vec![0u64; bbox.area.div_ceil(64)];
                for &(cx, cy) in &cells {
                    let bit = bbox.bit(cx, cy);
                    let (word, mask) = (bit / 64, 1u64 << (bit % 64));
                    if seen[word] & mask == 0 {
                        seen[word] |= mask;
                        self.cells.insert(pack(cx, cy));
                    }
                }
            }
            None => self
                .cells
                .extend(cells.iter().map(|&(cx, cy)| pack(cx, cy))),
        }
        Ok(self.cells.len() - before)
    }

    pub fn count(&self) -> usize {
        self.cells.len()
    }

    /// Visited cells as `(cx, cy)` pairs, sorted so the output is deterministic.
    pub fn cells(&self) -> Vec<(i64, i64)> {
        let mut out: Vec<(i64, i64)> = self
            .cells
            .iter()
            .map(|&k| {
                let (cx, cy) = unpack(k);
                (cx as i64, cy as i64)
            })
            .collect();
        out.sort_unstable();
        out
    }

    pub fn clear(&mut self) {
        self.cells.clear();
    }

    /// Add every cell of `other` (which must use the same bin size).
    pub fn union(&mut self, other: &CoverageGrid) -> CoreResult<()> {
        if other.bin_size != self.bin_size {
            return core_err!(
                "other: bin_size {} differs from this grid's {}",
                other.bin_size,
                self.bin_size
            );
        }
        self.cells.extend(other.cells.iter().copied());
        Ok(())
    }

    /// Rebuild from saved cells (for checkpoints).
    pub fn from_cells(bin_size: f64, cells: &[(i64, i64)]) -> CoreResult<Self> {
        let mut grid = CoverageGrid::new(bin_size)?;
        for &(cx, cy) in cells {
            let (Ok(x), Ok(y)) = (i32::try_from(cx), i32::try_from(cy)) else {
                return core_err!("cells: cell ({cx}, {cy}) does not fit in 32 bits");
            };
            grid.cells.insert(pack(x, y));
        }
        Ok(grid)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Rng;

    fn reference_count(xy: &[f64], bin: f64) -> usize {
        let mut v: Vec<(i64, i64)> = xy
            .chunks_exact(2)
            .map(|p| ((p[0] / bin).floor() as i64, (p[1] / bin).floor() as i64))
            .collect();
        v.sort_unstable();
        v.dedup();
        v.len()
    }

    #[test]
    fn counts_match_sort_unique_reference() {
        let mut rng = Rng::seed_from_u64(5);
        for &bin in &[1.0, 0.5, 2.5] {
            let xy: Vec<f64> = (0..20_000).map(|_| rng.uniform() * 60.0 - 30.0).collect();
            let mut g = CoverageGrid::new(bin).unwrap();
            let new = g.add(&xy).unwrap();
            assert_eq!(g.count(), reference_count(&xy, bin));
            assert_eq!(new, g.count());
            assert_eq!(g.add(&xy).unwrap(), 0);
        }
    }

    #[test]
    fn fast_floor_matches_floor() {
        let mut rng = Rng::seed_from_u64(9);
        for _ in 0..100_000 {
            let v = (rng.uniform() - 0.5) * 1e4;
            assert_eq!(floor_i32(v) as f64, v.floor(), "{v}");
        }
        for v in [
            -1.0,
            -0.0,
            0.0,
            1.0,
            -2.5,
            2.5,
            -1e-300,
            2147483647.0,
            -2147483647.0,
        ] {
            assert_eq!(floor_i32(v) as f64, v.floor(), "{v}");
        }
    }

    #[test]
    fn negative_coordinates_floor_down() {
        let mut g = CoverageGrid::new(1.0).unwrap();
        g.add(&[-0.5, -0.5, 0.5, 0.5, -1.0, 0.0, -0.999, 0.999])
            .unwrap();
        assert_eq!(g.cells(), vec![(-1, -1), (-1, 0), (0, 0)]);
    }

    #[test]
    fn union_and_clear() {
        let mut a = CoverageGrid::new(1.0).unwrap();
        let mut b = CoverageGrid::new(1.0).unwrap();
        a.add(&[0.1, 0.1, 1.1, 0.1]).unwrap();
        b.add(&[1.5, 0.5, 3.0, 3.0]).unwrap();
        a.union(&b).unwrap();
        assert_eq!(a.count(), 3);
        assert!(a.union(&CoverageGrid::new(2.0).unwrap()).is_err());
        a.clear();
        assert_eq!(a.count(), 0);
    }

    #[test]
    fn bad_input_is_refused_without_partial_update() {
        assert!(CoverageGrid::new(0.0).is_err());
        assert!(CoverageGrid::new(f64::NAN).is_err());
        let mut g = CoverageGrid::new(1.0).unwrap();
        assert!(g.add(&[0.0, 0.0, 1e300, 0.0]).is_err());
        assert!(g.add(&[0.0, f64::INFINITY]).is_err());
        assert!(g.add(&[0.0]).is_err());
        assert_eq!(g.count(), 0);
    }

    #[test]
    fn from_cells_roundtrip() {
        let mut g = CoverageGrid::new(1.0).unwrap();
        g.add(&[0.5, 0.5, -3.2, 7.9]).unwrap();
        let h = CoverageGrid::from_cells(1.0, &g.cells()).unwrap();
        assert_eq!(h.cells(), g.cells());
        assert!(CoverageGrid::from_cells(1.0, &[(1 << 40, 0)]).is_err());
    }
}

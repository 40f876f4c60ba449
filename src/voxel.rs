//! Voxel-grid selection (as KISS-ICP downsamples): points grouped by the cube of a regular grid
//! they fall in, one representative per cube. Which points a grid keeps depends only on the
//! points, the cube size and the grid's phase, so a uniform grid replaces a random subset: the
//! observed band and the model surface are both thinned this way (issue 11: the sample must not
//! decide the answer).

use nalgebra::{Point3, Vector3};

/// Cube coordinates are clamped to ±2²⁰, so a key packs into 63 bits.
const KEY_RANGE: i64 = 1 << 20;

/// A regular grid of cubes of edge `size` (m) whose origin is shifted by `phase` (fractions of
/// a cube, each in [0, 1)).
#[derive(Clone, Copy, Debug)]
pub struct Grid {
    pub size: f64,
    pub phase: Vector3<f64>,
}

impl Grid {
    /// The cube's key: (group, packed cube coordinates) as one number, group first, the cube's
    /// 63 bits next, bits 0-32 left for an index (`cells`).
    fn key(&self, p: &Point3<f64>, group: u32) -> u128 {
        let c = |x: f64, f: f64| -> u64 {
            let k = (x / self.size + f).floor();
            let k = if k.is_finite() { k as i64 } else { 0 };
            (k.clamp(-KEY_RANGE + 1, KEY_RANGE - 1) + KEY_RANGE) as u64
        };
        let (x, y, z) = (
            c(p.x, self.phase.x),
            c(p.y, self.phase.y),
            c(p.z, self.phase.z),
        );
        ((group as u128) << 96) | ((((x << 42) | (y << 21) | z) as u128) << INDEX_BITS)
    }

    /// The points grouped by cube (points of different `group`s never share one), in a fixed
    /// order: by group, then cube; inside a cube by index.
    pub fn cells(&self, points: &[Point3<f64>], group: &[u32]) -> Cells {
        // Key and index in one number: sorting it orders by group, cube, then index.
        let mut keyed: Vec<u128> = points
            .iter()
            .enumerate()
            .map(|(i, p)| self.key(p, group.get(i).copied().unwrap_or(0)) | i as u128)
            .collect();
        keyed.sort_unstable();
        let mut cells = Cells {
            order: Vec::with_capacity(keyed.len()),
            ends: Vec::new(),
        };
        let mut last = None;
        for k in keyed {
            let cube = k >> INDEX_BITS;
            if last.is_some_and(|l| l != cube) {
                cells.ends.push(cells.order.len());
            }
            last = Some(cube);
            cells.order.push((k & INDEX_MASK) as usize);
        }
        if last.is_some() {
            cells.ends.push(cells.order.len());
        }
        cells
    }

    /// How many cubes the points occupy.
    pub fn count(&self, points: &[Point3<f64>], group: &[u32]) -> usize {
        if group.is_empty() {
            // One group: the cube's 63 bits alone (a shorter sort).
            let mut keys: Vec<u64> = points
                .iter()
                .map(|p| (self.key(p, 0) >> INDEX_BITS) as u64)
                .collect();
            keys.sort_unstable();
            keys.dedup();
            return keys.len();
        }
        let mut keys: Vec<u128> = points
            .iter()
            .enumerate()
            .map(|(i, p)| self.key(p, group.get(i).copied().unwrap_or(0)))
            .collect();
        keys.sort_unstable();
        keys.dedup();
        keys.len()
    }
}

/// Bits of a cell key left for the point's index: more points than this cannot be held in
/// memory (2^33 points of 24 bytes).
const INDEX_BITS: u32 = 33;
const INDEX_MASK: u128 = (1 << INDEX_BITS) - 1;

/// Points grouped by cube: the indices cube after cube, and where each cube's run ends.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Cells {
    order: Vec<usize>,
    ends: Vec<usize>,
}

impl Cells {
    /// How many cubes.
    pub fn len(&self) -> usize {
        self.ends.len()
    }

    pub fn is_empty(&self) -> bool {
        self.ends.is_empty()
    }

    /// Each cube's point indices, in order.
    pub fn iter(&self) -> impl Iterator<Item = &[usize]> + '_ {
        let starts = std::iter::once(0).chain(self.ends.iter().copied());
        starts.zip(&self.ends).map(move |(s, &e)| &self.order[s..e])
    }
}

/// The cube size at which about `target` cubes are occupied (`count(size)` says how many are),
/// from a first guess `start`: secant steps on log(count) against log(size) (a surface gives a
/// slope of -2, a thin band -1). The same inputs give the same size.
pub fn size_for(target: usize, start: f64, count: impl Fn(f64) -> usize) -> f64 {
    let goal = (target.max(1) as f64).ln();
    let at = |size: f64| (count(size).max(1) as f64).ln();
    let mut size = start;
    let mut n = at(size);
    let mut slope = -2.0;
    for _ in 0..6 {
        if (n - goal).abs() < 0.05 {
            break;
        }
        let next = size * ((goal - n) / slope).clamp(-1.5, 1.5).exp();
        let m = at(next);
        if next != size && m != n {
            slope = ((m - n) / (next.ln() - size.ln())).clamp(-3.0, -0.5);
        }
        (size, n) = (next, m);
    }
    size
}

/// The centroid of the points `idx`.
pub fn centroid(points: &[Point3<f64>], idx: &[usize]) -> Point3<f64> {
    let s = idx
        .iter()
        .fold(Vector3::zeros(), |s, &i| s + points[i].coords);
    Point3::from(s / idx.len().max(1) as f64)
}

/// Of the points `idx`, the one nearest their centroid (ties to the lower index).
pub fn medoid(points: &[Point3<f64>], idx: &[usize]) -> usize {
    let c = centroid(points, idx);
    let mut best = (f64::INFINITY, usize::MAX);
    for &i in idx {
        let d = (points[i] - c).norm_squared();
        if d < best.0 || (d == best.0 && i < best.1) {
            best = (d, i);
        }
    }
    best.1
}

#[cfg(test)]
mod tests {
    use super::*;

    fn plane(n: usize) -> Vec<Point3<f64>> {
        (0..n * n)
            .map(|i| Point3::new((i % n) as f64 * 1e-3, (i / n) as f64 * 1e-3, 0.5))
            .collect()
    }

    #[test]
    fn cells_partition_the_points_deterministically() {
        let p = plane(100);
        let g = Grid {
            size: 0.01,
            phase: Vector3::new(0.3, 0.7, 0.1),
        };
        let cells = g.cells(&p, &[]);
        let mut all: Vec<usize> = cells.iter().flatten().copied().collect();
        all.sort_unstable();
        assert_eq!(all, (0..p.len()).collect::<Vec<_>>());
        assert_eq!(cells.len(), g.count(&p, &[]));
        assert_eq!(cells, g.cells(&p, &[]));
        // A 0.1 m square on a 1 cm grid at a phase: 10 or 11 cubes a side.
        assert!((100..=121).contains(&cells.len()), "{}", cells.len());
    }

    #[test]
    fn groups_never_share_a_cube() {
        let p = vec![Point3::origin(); 4];
        let g = Grid {
            size: 1.0,
            phase: Vector3::zeros(),
        };
        assert_eq!(g.count(&p, &[0, 1, 1, 2]), 3);
    }

    #[test]
    fn size_for_reaches_about_the_target() {
        let p = plane(200);
        let phase = Vector3::new(0.5, 0.5, 0.5);
        let count = |size| Grid { size, phase }.count(&p, &[]);
        let s = size_for(1000, 0.05, count);
        let n = count(s);
        assert!((800..=1250).contains(&n), "{n} cubes at {s}");
    }

    #[test]
    fn far_and_non_finite_points_do_not_panic() {
        let p = vec![
            Point3::new(1e300, -1e300, 0.0),
            Point3::new(f64::NAN, 0.0, f64::INFINITY),
        ];
        let g = Grid {
            size: 1e-3,
            phase: Vector3::zeros(),
        };
        assert_eq!(g.cells(&p, &[]).iter().flatten().count(), 2);
        assert_eq!(medoid(&p, &[0]), 0);
    }
}

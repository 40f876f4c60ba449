//! Voxel-grid selection (as KISS-ICP downsamples): points grouped by the cube of a regular grid
//! they fall in, one representative per cube. Which points a grid keeps depends only on the
//! points, the cube size and the grid's phase, so a uniform grid replaces a random subset: the
//! observed band and the model surface are both thinned this way (issue 11: the sample must not
//! decide the answer).

use std::collections::hash_map::RandomState;
use std::collections::HashMap;
use std::hash::{BuildHasher, Hasher};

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
    /// 63 bits after it.
    fn key(&self, p: &Point3<f64>, group: u32) -> u128 {
        let c = |x: f64, f: f64| -> u64 {
            (floor_i64(x / self.size + f).clamp(-KEY_RANGE + 1, KEY_RANGE - 1) + KEY_RANGE) as u64
        };
        let (x, y, z) = (
            c(p.x, self.phase.x),
            c(p.y, self.phase.y),
            c(p.z, self.phase.z),
        );
        ((group as u128) << 63) | ((x << 42) | (y << 21) | z) as u128
    }

    /// Each cube's key, numbered from 0 in order of first appearance; `each` gets every
    /// point's cube number in point order.
    fn cubes(&self, points: &[Point3<f64>], group: &[u32], mut each: impl FnMut(u32)) -> Vec<u128> {
        let mut slot: HashMap<u128, u32, KeyHashing> = HashMap::with_hasher(KeyHashing::new());
        let mut keys = Vec::new();
        let mut last: Option<(u128, u32)> = None;
        for (i, p) in points.iter().enumerate() {
            let k = self.key(p, group.get(i).copied().unwrap_or(0));
            // Neighbours in an image often share a cube: the last cube is not looked up.
            if let Some((_, id)) = last.filter(|&(lk, _)| lk == k) {
                each(id);
                continue;
            }
            // A cube's number fits 32 bits: more points than that (96 GiB of them) are
            // never held.
            let id = *slot.entry(k).or_insert_with(|| {
                keys.push(k);
                (keys.len() - 1) as u32
            });
            last = Some((k, id));
            each(id);
        }
        keys
    }

    /// The points grouped by cube (points of different `group`s never share one), in a fixed
    /// order: by group, then cube; inside a cube by index.
    pub fn cells(&self, points: &[Point3<f64>], group: &[u32]) -> Cells {
        // Points are grouped by hashing their cube (one pass), the cubes (far fewer) sorted by
        // key, and the indices placed cube after cube in index order (a counting sort).
        let mut ids = Vec::with_capacity(points.len());
        let keys = self.cubes(points, group, |id| ids.push(id));
        let mut by_key: Vec<u32> = (0..keys.len() as u32).collect();
        by_key.sort_unstable_by_key(|&c| keys[c as usize]);
        let mut rank = vec![0u32; keys.len()];
        for (r, &c) in by_key.iter().enumerate() {
            rank[c as usize] = r as u32;
        }
        let mut ends = vec![0usize; keys.len()];
        for &c in &ids {
            ends[rank[c as usize] as usize] += 1;
        }
        let mut next = Vec::with_capacity(keys.len());
        let mut total = 0;
        for e in ends.iter_mut() {
            next.push(total);
            total += *e;
            *e = total;
        }
        let mut order = vec![0usize; ids.len()];
        for (i, &c) in ids.iter().enumerate() {
            let r = rank[c as usize] as usize;
            order[next[r]] = i;
            next[r] += 1;
        }
        Cells { order, ends }
    }

    /// How many cubes the points occupy.
    pub fn count(&self, points: &[Point3<f64>], group: &[u32]) -> usize {
        self.cubes(points, group, |_| {}).len()
    }
}

/// `x.floor() as i64` for a finite `x` (saturating), 0 for a NaN or an infinity; without a
/// call to libm's `floor` (the baseline x86-64 target has no rounding instruction).
fn floor_i64(x: f64) -> i64 {
    if !x.is_finite() {
        return 0;
    }
    let t = x as i64;
    if (t as f64) > x {
        t.saturating_sub(1)
    } else {
        t
    }
}

/// Hashes a cube key (the `HashMap` of `Grid::cubes`): the key's two halves folded, a secret
/// drawn per map added, mixed by splitmix64's finaliser (its low bits alone would otherwise
/// pick the buckets). The secret keeps points crafted to fall in one bucket from making the
/// grouping quadratic; the cells' order does not depend on it (the cubes are sorted by key).
struct KeyHashing(u64);

impl KeyHashing {
    fn new() -> Self {
        KeyHashing(RandomState::new().hash_one(0x5eed_u64))
    }
}

impl BuildHasher for KeyHashing {
    type Hasher = KeyHasher;

    fn build_hasher(&self) -> KeyHasher {
        KeyHasher(self.0)
    }
}

struct KeyHasher(u64);

impl Hasher for KeyHasher {
    fn finish(&self) -> u64 {
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }

    fn write(&mut self, bytes: &[u8]) {
        for &b in bytes {
            self.0 = self.0.rotate_left(8) ^ u64::from(b);
        }
    }

    fn write_u128(&mut self, k: u128) {
        self.0 ^= (k as u64) ^ ((k >> 64) as u64).wrapping_mul(0x9e37_79b9_7f4a_7c15);
    }
}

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

    /// The cells are those of sorting the points by (group, cube, index), which the grid's
    /// first version did (the answer of every user of the grid rests on this order).
    #[test]
    fn cells_are_in_the_order_of_a_sort_by_group_cube_and_index() {
        let mut r = crate::rng::Rng::new(5);
        let p: Vec<Point3<f64>> = (0..5000)
            .map(|_| Point3::new(r.normal(), r.normal(), r.uniform()) * 0.2)
            .collect();
        let group: Vec<u32> = (0..p.len()).map(|i| (i % 7 == 0) as u32 * 3).collect();
        for size in [0.003, 0.02, 0.3] {
            let g = Grid {
                size,
                phase: Vector3::new(0.1, 0.5, 0.9),
            };
            for grp in [&[][..], &group[..]] {
                let mut sorted: Vec<usize> = (0..p.len()).collect();
                let key = |i: usize| g.key(&p[i], grp.get(i).copied().unwrap_or(0));
                sorted.sort_by_key(|&i| (key(i), i));
                let cells = g.cells(&p, grp);
                let flat: Vec<usize> = cells.iter().flatten().copied().collect();
                assert_eq!(flat, sorted);
                let mut cubes: Vec<u128> = sorted.iter().map(|&i| key(i)).collect();
                cubes.dedup();
                assert_eq!(cells.len(), cubes.len());
                assert_eq!(g.count(&p, grp), cubes.len());
                assert!(cells.iter().all(|c| c.iter().all(|&i| key(i) == key(c[0]))));
            }
        }
    }

    #[test]
    fn floor_is_libms_floor() {
        let mut r = crate::rng::Rng::new(2);
        let mut xs = vec![
            0.0, -0.0, 0.5, -0.5, 1.0, -1.0, 1e300, -1e300, 9.3e18, -9.3e18,
        ];
        xs.extend([
            f64::MIN_POSITIVE,
            -f64::MIN_POSITIVE,
            4503599627370495.5,
            -4503599627370495.5,
        ]);
        xs.extend((0..10000).map(|_| r.normal() * 10f64.powi((r.uniform() * 30.0) as i32 - 10)));
        for x in xs {
            assert_eq!(floor_i64(x), x.floor() as i64, "{x}");
        }
        for x in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
            assert_eq!(floor_i64(x), 0);
        }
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

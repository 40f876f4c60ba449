//! A static 3-D KD-tree for nearest-neighbour queries within a radius (DESIGN.md: replaces the
//! reference's exhaustive O(M·N) search). Built once per configuration; queries are read-only.

use nalgebra::Point3;

const LEAF: usize = 24;
/// A point's kept match before it has one (`nearest_within_kept`).
const NO_MATCH: u32 = u32::MAX;
/// Marks a leaf in `Node::a` (the rest of `a` is its first point).
const LEAF_FLAG: u32 = 1 << 31;
/// The nodes waiting are at most one per level of the current path, and a median split
/// halves its points: a tree of fewer than 2³¹ points is at most 31 levels deep.
const STACK: usize = 64;

/// A split (its left child the next node, its right `b`) or a leaf (`a` = `LEAF_FLAG` | first
/// point, `b` = one past its last), with the tight box of its points.
#[derive(Clone, Copy, Debug)]
struct Node {
    lo: [f64; 3],
    hi: [f64; 3],
    a: u32,
    b: u32,
}

impl Node {
    /// Squared distance from `q` to the box: the sum of the squares of the per-axis gaps
    /// (0 inside). Floating-point rounding is monotonic and a box's faces are coordinates
    /// of its points, so this never exceeds the computed squared distance of any of them.
    #[inline]
    fn gap2(&self, q: &[f64; 3]) -> f64 {
        let gap = |d: usize| (self.lo[d] - q[d]).max(q[d] - self.hi[d]).max(0.0);
        gap(0).powi(2) + gap(1).powi(2) + gap(2).powi(2)
    }
}

#[derive(Clone, Debug)]
pub struct KdTree {
    /// Coordinates in tree order, one array per axis (a leaf's are contiguous), and the
    /// original index of each point.
    xyz: [Vec<f64>; 3],
    index: Vec<u32>,
    /// Position in tree order of each original index.
    slot: Vec<u32>,
    nodes: Vec<Node>,
}

impl KdTree {
    pub fn new(points: &[Point3<f64>]) -> Self {
        let mut order: Vec<u32> = (0..points.len() as u32).collect();
        let mut nodes = Vec::new();
        if !points.is_empty() {
            build(points, &mut order, 0, &mut nodes);
        }
        let mut slot = vec![0; points.len()];
        for (k, &i) in order.iter().enumerate() {
            slot[i as usize] = k as u32;
        }
        let axis = |d: usize| order.iter().map(|&i| points[i as usize][d]).collect();
        KdTree {
            xyz: [axis(0), axis(1), axis(2)],
            index: order,
            slot,
            nodes,
        }
    }

    /// Nearest point within `radius`: (original index, squared distance).
    pub fn nearest_within(&self, q: &Point3<f64>, radius: f64) -> Option<(usize, f64)> {
        self.nearest_within_hint(q, radius, None)
    }

    /// The same, starting from a guess (e.g. the previous iteration's match): the guess only
    /// tightens the search bound, so the answer is exactly that of `nearest_within`.
    pub fn nearest_within_hint(
        &self,
        q: &Point3<f64>,
        radius: f64,
        hint: Option<usize>,
    ) -> Option<(usize, f64)> {
        self.nearest_within_squared(q, radius * radius, hint)
    }

    /// `nearest_within_hint` from the match `kept` holds (a point's last one, or none yet),
    /// which then holds this search's when it found one.
    pub fn nearest_within_kept(
        &self,
        q: &Point3<f64>,
        radius: f64,
        kept: &mut u32,
    ) -> Option<(usize, f64)> {
        let hint = (*kept != NO_MATCH).then_some(*kept as usize);
        let found = self.nearest_within_hint(q, radius, hint);
        if let Some((i, _)) = found {
            *kept = i as u32;
        }
        found
    }

    /// Nearest point at a squared distance of at most `radius2` (e.g. the best found so far
    /// in another tree), from an optional guess as in `nearest_within_hint`.
    pub fn nearest_within_squared(
        &self,
        q: &Point3<f64>,
        radius2: f64,
        hint: Option<usize>,
    ) -> Option<(usize, f64)> {
        let root = self.nodes.first()?;
        // No distance to a NaN compares: nothing is within any radius (every box would be
        // entered, at the cost of the whole tree).
        if q.coords.iter().any(|v| v.is_nan()) {
            return None;
        }
        let q = [q.x, q.y, q.z];
        let mut best = (u32::MAX, radius2);
        if let Some(&k) = hint.and_then(|h| self.slot.get(h)) {
            let d = self.dist2(k as usize, &q);
            if d <= best.1 {
                best = (self.index[k as usize], d);
            }
        }
        let g = root.gap2(&q);
        if g <= best.1 {
            self.search(&q, g, &mut best);
        }
        (best.0 != u32::MAX).then_some((best.0 as usize, best.1))
    }

    #[inline]
    fn dist2(&self, k: usize, q: &[f64; 3]) -> f64 {
        let [x, y, z] = &self.xyz;
        (x[k] - q[0]).powi(2) + (y[k] - q[1]).powi(2) + (z[k] - q[2]).powi(2)
    }

    /// Depth first from the root (at squared distance `root_gap`), the nearer child's box
    /// first; a box farther than the best found by then is skipped (no point in it can be
    /// nearer), so the answer is exactly the exhaustive search's.
    fn search(&self, q: &[f64; 3], root_gap: f64, best: &mut (u32, f64)) {
        let mut stack = [(0u32, 0.0f64); STACK];
        stack[0].1 = root_gap;
        let mut top = 1;
        while top > 0 {
            top -= 1;
            let (mut node, gap) = stack[top];
            if gap > best.1 {
                continue;
            }
            loop {
                let n = &self.nodes[node as usize];
                if n.a & LEAF_FLAG != 0 {
                    self.scan((n.a & !LEAF_FLAG) as usize, n.b as usize, q, best);
                    break;
                }
                let (left, right) = (node + 1, n.b);
                let gl = self.nodes[left as usize].gap2(q);
                let gr = self.nodes[right as usize].gap2(q);
                let ((near, gn), (far, gf)) = if gl <= gr {
                    ((left, gl), (right, gr))
                } else {
                    ((right, gr), (left, gl))
                };
                if gn > best.1 {
                    break;
                }
                debug_assert!(top < STACK);
                if gf <= best.1 && top < STACK {
                    stack[top] = (far, gf);
                    top += 1;
                }
                node = near;
            }
        }
    }

    /// The leaf's points `start..end` against the best so far.
    #[inline]
    fn scan(&self, start: usize, end: usize, q: &[f64; 3], best: &mut (u32, f64)) {
        for k in start..end {
            let d = self.dist2(k, q);
            // Ties go to the lower original index, so results do not depend on layout.
            if d < best.1 || (d == best.1 && self.index[k] < best.0) {
                *best = (self.index[k], d);
            }
        }
    }
}

/// Sizes the kept matches of `points` query points for `KdTree::nearest_within_kept`: none
/// kept when they were kept for another number of points.
pub fn keep_matches(kept: &mut Vec<u32>, points: usize) {
    if kept.len() != points {
        *kept = vec![NO_MATCH; points];
    }
}

/// Splits `order` (indices into `points`; the slice starting at `offset` of the final order) at
/// the median of its widest axis; the left subtree's nodes follow the split's.
fn build(points: &[Point3<f64>], order: &mut [u32], offset: usize, nodes: &mut Vec<Node>) -> u32 {
    let id = nodes.len() as u32;
    let n = order.len();
    let mut lo = [f64::INFINITY; 3];
    let mut hi = [f64::NEG_INFINITY; 3];
    for &i in order.iter() {
        let p = &points[i as usize];
        for d in 0..3 {
            lo[d] = lo[d].min(p[d]);
            hi[d] = hi[d].max(p[d]);
        }
    }
    if n <= LEAF {
        nodes.push(Node {
            lo,
            hi,
            a: LEAF_FLAG | offset as u32,
            b: (offset + n) as u32,
        });
        return id;
    }
    let dim = (0..3)
        .max_by(|&a, &b| (hi[a] - lo[a]).total_cmp(&(hi[b] - lo[b])))
        .unwrap_or(0);
    let mid = n / 2;
    order.select_nth_unstable_by(mid, |&a, &b| {
        points[a as usize][dim]
            .total_cmp(&points[b as usize][dim])
            .then(a.cmp(&b))
    });
    nodes.push(Node {
        lo,
        hi,
        a: 0,
        b: 0, // the right child, set below
    });
    let (l, r) = order.split_at_mut(mid);
    build(points, l, offset, nodes);
    let right = build(points, r, offset + mid, nodes);
    nodes[id as usize].b = right;
    id
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Rng;

    #[test]
    fn matches_brute_force() {
        let mut r = Rng::new(5);
        let pts: Vec<Point3<f64>> = (0..3000)
            .map(|_| Point3::new(r.uniform(), r.uniform(), r.uniform() * 0.2))
            .collect();
        let t = KdTree::new(&pts);
        for _ in 0..500 {
            let q = Point3::new(r.uniform() * 1.2 - 0.1, r.uniform(), r.uniform() * 0.3);
            let brute = pts
                .iter()
                .enumerate()
                .map(|(i, p)| (i, (p - q).norm_squared()))
                .filter(|(_, d)| *d <= 0.05f64.powi(2))
                .min_by(|a, b| a.1.total_cmp(&b.1));
            assert_eq!(t.nearest_within(&q, 0.05), brute);
            let hint = Some(r.below(pts.len()));
            assert_eq!(t.nearest_within_hint(&q, 0.05, hint), brute);
        }
        assert!(KdTree::new(&[])
            .nearest_within(&Point3::origin(), 1.0)
            .is_none());
        assert!(t
            .nearest_within_hint(&Point3::new(0.5, f64::NAN, 0.1), 1.0, Some(3))
            .is_none());
    }

    /// Points on a coarse lattice, each twice: many exact ties in distance and on the split
    /// planes. The answer is the lowest index among the nearest, as the exhaustive search's.
    #[test]
    fn ties_go_to_the_lowest_index_as_in_brute_force() {
        let mut r = Rng::new(7);
        let mut pts: Vec<Point3<f64>> = (0..1500)
            .map(|_| {
                let c = |r: &mut Rng| r.below(8) as f64 * 0.01;
                Point3::new(c(&mut r), c(&mut r), c(&mut r))
            })
            .collect();
        pts.extend(pts.clone());
        let t = KdTree::new(&pts);
        for _ in 0..2000 {
            // Queries on the lattice, half-way between its points, or anywhere.
            let q = match r.below(3) {
                0 => pts[r.below(pts.len())],
                1 => Point3::new(0.005, 0.015, 0.025) + pts[r.below(pts.len())].coords,
                _ => Point3::new(r.uniform(), r.uniform(), r.uniform()) * 0.08,
            };
            let radius = [0.004, 0.0087, 0.03][r.below(3)];
            let brute = pts
                .iter()
                .enumerate()
                .map(|(i, p)| (i, (p - q).norm_squared()))
                .filter(|(_, d)| *d <= radius * radius)
                .min_by(|a, b| a.1.total_cmp(&b.1));
            let found = t.nearest_within(&q, radius);
            assert_eq!(found.map(|f| f.0), brute.map(|b| b.0), "query {q:?}");
            let hint = Some(r.below(pts.len()));
            assert_eq!(
                t.nearest_within_hint(&q, radius, hint).map(|f| f.0),
                brute.map(|b| b.0)
            );
        }
    }
}

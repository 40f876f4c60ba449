//! A static 3-D KD-tree for nearest-neighbour queries within a radius (DESIGN.md: replaces the
//! reference's exhaustive O(M·N) search). Built once per configuration; queries are read-only.

use nalgebra::Point3;

const LEAF: usize = 24;

#[derive(Clone, Debug)]
enum Node {
    Leaf {
        start: u32,
        end: u32,
    },
    Split {
        dim: u8,
        value: f64,
        left: u32,
        right: u32,
    },
}

#[derive(Clone, Debug)]
pub struct KdTree {
    /// Points in tree order, and the original index of each.
    points: Vec<[f64; 3]>,
    index: Vec<u32>,
    /// Position in `points` of each original index.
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
        KdTree {
            points: order
                .iter()
                .map(|&i| points[i as usize].coords.into())
                .collect(),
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

    /// Nearest point at a squared distance of at most `radius2` (e.g. the best found so far
    /// in another tree), from an optional guess as in `nearest_within_hint`.
    pub fn nearest_within_squared(
        &self,
        q: &Point3<f64>,
        radius2: f64,
        hint: Option<usize>,
    ) -> Option<(usize, f64)> {
        if self.nodes.is_empty() {
            return None;
        }
        let q = [q.x, q.y, q.z];
        let mut best = (u32::MAX, radius2);
        if let Some(&k) = hint.and_then(|h| self.slot.get(h)) {
            let d = dist2(&self.points[k as usize], &q);
            if d <= best.1 {
                best = (self.index[k as usize], d);
            }
        }
        self.search(0, &q, &mut best);
        (best.0 != u32::MAX).then_some((best.0 as usize, best.1))
    }

    fn search(&self, node: u32, q: &[f64; 3], best: &mut (u32, f64)) {
        match &self.nodes[node as usize] {
            Node::Leaf { start, end } => {
                for k in *start as usize..*end as usize {
                    let d = dist2(&self.points[k], q);
                    // Ties go to the lower original index, so results do not depend on layout.
                    if d < best.1 || (d == best.1 && self.index[k] < best.0) {
                        *best = (self.index[k], d);
                    }
                }
            }
            Node::Split {
                dim,
                value,
                left,
                right,
            } => {
                let diff = q[*dim as usize] - value;
                let (near, far) = if diff < 0.0 {
                    (*left, *right)
                } else {
                    (*right, *left)
                };
                self.search(near, q, best);
                if diff * diff <= best.1 {
                    self.search(far, q, best);
                }
            }
        }
    }
}

#[inline]
fn dist2(p: &[f64; 3], q: &[f64; 3]) -> f64 {
    (p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2)
}

/// Splits `order` (indices into `points`; the slice starting at `offset` of the final order) at
/// the median of its widest axis.
fn build(points: &[Point3<f64>], order: &mut [u32], offset: usize, nodes: &mut Vec<Node>) -> u32 {
    let id = nodes.len() as u32;
    let n = order.len();
    if n <= LEAF {
        nodes.push(Node::Leaf {
            start: offset as u32,
            end: (offset + n) as u32,
        });
        return id;
    }
    let mut lo = [f64::INFINITY; 3];
    let mut hi = [f64::NEG_INFINITY; 3];
    for &i in order.iter() {
        let p = &points[i as usize];
        for d in 0..3 {
            lo[d] = lo[d].min(p[d]);
            hi[d] = hi[d].max(p[d]);
        }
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
    let value = points[order[mid] as usize][dim];
    nodes.push(Node::Leaf { start: 0, end: 0 }); // replaced below
    let (l, r) = order.split_at_mut(mid);
    let left = build(points, l, offset, nodes);
    let right = build(points, r, offset + mid, nodes);
    nodes[id as usize] = Node::Split {
        dim: dim as u8,
        value,
        left,
        right,
    };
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
    }
}

//! A static 3-D KD-tree for nearest-neighbour queries within a radius (DESIGN.md: replaces the
//! reference's exhaustive O(M·N) search). Built once per configuration; queries are read-only.

use nalgebra::Point3;

const LEAF: usize = 12;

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
    points: Vec<[f64; 3]>,
    index: Vec<u32>,
    nodes: Vec<Node>,
}

impl KdTree {
    pub fn new(points: &[Point3<f64>]) -> Self {
        let mut t = KdTree {
            points: points.iter().map(|p| [p.x, p.y, p.z]).collect(),
            index: (0..points.len() as u32).collect(),
            nodes: Vec::new(),
        };
        if !points.is_empty() {
            t.build(0, points.len());
        }
        t
    }

    fn build(&mut self, start: usize, end: usize) -> u32 {
        let id = self.nodes.len() as u32;
        if end - start <= LEAF {
            self.nodes.push(Node::Leaf {
                start: start as u32,
                end: end as u32,
            });
            return id;
        }
        let mut lo = [f64::INFINITY; 3];
        let mut hi = [f64::NEG_INFINITY; 3];
        for p in &self.points[start..end] {
            for d in 0..3 {
                lo[d] = lo[d].min(p[d]);
                hi[d] = hi[d].max(p[d]);
            }
        }
        let dim = (0..3)
            .max_by(|&a, &b| (hi[a] - lo[a]).total_cmp(&(hi[b] - lo[b])))
            .unwrap_or(0);
        let mid = (start + end) / 2;
        // Keep points and their original indices together while partitioning.
        let mut pairs: Vec<([f64; 3], u32)> = self.points[start..end]
            .iter()
            .copied()
            .zip(self.index[start..end].iter().copied())
            .collect();
        pairs.select_nth_unstable_by(mid - start, |a, b| {
            a.0[dim].total_cmp(&b.0[dim]).then(a.1.cmp(&b.1))
        });
        for (k, (p, i)) in pairs.into_iter().enumerate() {
            self.points[start + k] = p;
            self.index[start + k] = i;
        }
        let value = self.points[mid][dim];
        self.nodes.push(Node::Leaf { start: 0, end: 0 }); // placeholder
        let left = self.build(start, mid);
        let right = self.build(mid, end);
        self.nodes[id as usize] = Node::Split {
            dim: dim as u8,
            value,
            left,
            right,
        };
        id
    }

    /// Nearest point within `radius`: (original index, squared distance).
    pub fn nearest_within(&self, q: &Point3<f64>, radius: f64) -> Option<(usize, f64)> {
        self.nearest_within_where(q, radius, |_| true)
    }

    /// Nearest point within `radius` among those whose original index passes `keep`.
    pub fn nearest_within_where(
        &self,
        q: &Point3<f64>,
        radius: f64,
        keep: impl Fn(usize) -> bool,
    ) -> Option<(usize, f64)> {
        if self.nodes.is_empty() {
            return None;
        }
        let q = [q.x, q.y, q.z];
        let mut best = (u32::MAX, radius * radius);
        self.search(0, &q, &mut best, &keep);
        (best.0 != u32::MAX).then(|| (best.0 as usize, best.1))
    }

    fn search(
        &self,
        node: u32,
        q: &[f64; 3],
        best: &mut (u32, f64),
        keep: &impl Fn(usize) -> bool,
    ) {
        match &self.nodes[node as usize] {
            Node::Leaf { start, end } => {
                for k in *start as usize..*end as usize {
                    let p = &self.points[k];
                    let d = (p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2);
                    // Ties go to the lower original index, so results do not depend on layout.
                    if (d < best.1 || (d == best.1 && self.index[k] < best.0))
                        && keep(self.index[k] as usize)
                    {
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
                self.search(near, q, best, keep);
                if diff * diff <= best.1 {
                    self.search(far, q, best, keep);
                }
            }
        }
    }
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
        }
        assert!(KdTree::new(&[])
            .nearest_within(&Point3::origin(), 1.0)
            .is_none());
    }
}

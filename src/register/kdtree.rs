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

/// No parent (the root's).
const NONE: u32 = u32::MAX;
/// A tracked match is kept without a new search only when it is nearer than this (m) inside
/// what its bound allows: far above the rounding of distances between points of a cell (a
/// few 1e-16 m), far below any distance that matters.
const TRACK_MARGIN: f64 = 1e-9;

/// The best found so far by a search: what it is pruned by and how a point enters.
trait Best {
    /// Squared distance beyond which no point can change the answer.
    fn bound(&self) -> f64;
    /// Offers the point of original index `i` at squared distance `d`.
    fn offer(&mut self, i: u32, d: f64);
}

/// The nearest (original index, squared distance); ties to the lower original index, so
/// results do not depend on layout.
impl Best for (u32, f64) {
    #[inline]
    fn bound(&self) -> f64 {
        self.1
    }
    #[inline]
    fn offer(&mut self, i: u32, d: f64) {
        if d < self.1 || (d == self.1 && i < self.0) {
            *self = (i, d);
        }
    }
}

/// The nearest as `(u32, f64)` has it, and the smallest squared distance of any other point
/// (at most the search's radius): the bound a tracked match is kept by.
#[derive(Clone, Copy, Debug)]
struct Two {
    nearest: (u32, f64),
    other: f64,
}

impl Best for Two {
    #[inline]
    fn bound(&self) -> f64 {
        self.other
    }
    #[inline]
    fn offer(&mut self, i: u32, d: f64) {
        let (j, dj) = self.nearest;
        if i == j {
            return; // the nearest itself, seen again (from its leaf)
        }
        if d < dj || (d == dj && i < j) {
            self.other = self.other.min(dj);
            self.nearest = (i, d);
        } else if d < self.other {
            self.other = d;
        }
    }
}

/// A query point's match kept from one search to the next (`KdTree::nearest_within_tracked`):
/// where the last search was made, what it found, and a lower bound on the distance from there
/// to every other point. A query that moved by δ from there is still nearest to that point
/// when it lies within the bound less δ: no search is needed (an ICP near convergence moves
/// its points by micrometres).
#[derive(Clone, Copy, Debug)]
pub struct Track {
    at: [f64; 3],
    index: u32,
    other: f64,
}

impl Track {
    /// No search made yet, but one to start at point `index` (e.g. a neighbour's match).
    pub fn guess(index: usize) -> Self {
        Track {
            index: index as u32,
            ..Default::default()
        }
    }

    /// Whether a match or a guess is kept.
    pub fn is_kept(&self) -> bool {
        self.index != NO_MATCH
    }
}

impl Default for Track {
    fn default() -> Self {
        Track {
            at: [f64::NAN; 3],
            index: NO_MATCH,
            other: f64::NEG_INFINITY,
        }
    }
}

/// Every point within a fixed squared radius (`KdTree::within_from`).
struct Within<'a> {
    radius2: f64,
    out: &'a mut Vec<(u32, f64)>,
}

impl Best for Within<'_> {
    #[inline]
    fn bound(&self) -> f64 {
        self.radius2
    }
    #[inline]
    fn offer(&mut self, i: u32, d: f64) {
        if d <= self.radius2 {
            self.out.push((i, d));
        }
    }
}

/// A split (its left child the next node, its right `b`, `a` the axis) or a leaf (`a` =
/// `LEAF_FLAG` | first point, `b` = one past its last), with the tight box of its points.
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

/// The region only a node's points can lie in: every other point lies on or beyond one of its
/// faces, each a coordinate of a point (the near face of the sibling's box at each split above).
#[derive(Clone, Copy, Debug)]
struct Cell {
    lo: [f64; 3],
    hi: [f64; 3],
}

impl Cell {
    /// Whether every point within squared distance `r2` of `q` (in computed distances)
    /// lies strictly inside: then no point outside the node can be as near. The same
    /// monotonic-rounding argument as `Node::gap2`.
    #[inline]
    fn holds(&self, q: &[f64; 3], r2: f64) -> bool {
        (0..3).all(|d| {
            q[d] > self.lo[d]
                && q[d] < self.hi[d]
                && (q[d] - self.lo[d]).powi(2) > r2
                && (self.hi[d] - q[d]).powi(2) > r2
        })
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
    /// Per node: its parent (`NONE` for the root) and its cell.
    up: Vec<u32>,
    cells: Vec<Cell>,
    /// The leaf holding each position of tree order.
    leaf: Vec<u32>,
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
        let everywhere = Cell {
            lo: [f64::NEG_INFINITY; 3],
            hi: [f64::INFINITY; 3],
        };
        let mut up = vec![NONE; nodes.len()];
        let mut cells = vec![everywhere; nodes.len()];
        let mut leaf = vec![0; points.len()];
        // A node comes before its children.
        for (id, n) in nodes.iter().enumerate() {
            if n.a & LEAF_FLAG != 0 {
                leaf[(n.a & !LEAF_FLAG) as usize..n.b as usize].fill(id as u32);
                continue;
            }
            let (l, r, d) = (id + 1, n.b as usize, n.a as usize);
            up[l] = id as u32;
            up[r] = id as u32;
            // Every point of the right child lies at or beyond its box's low face on the
            // split axis, every point of the left at or below its box's high face.
            cells[l] = cells[id];
            cells[l].hi[d] = nodes[r].lo[d];
            cells[r] = cells[id];
            cells[r].lo[d] = nodes[l].hi[d];
        }
        KdTree {
            xyz: [axis(0), axis(1), axis(2)],
            index: order,
            slot,
            nodes,
            up,
            cells,
            leaf,
        }
    }

    /// Nearest point within `radius`: (original index, squared distance).
    pub fn nearest_within(&self, q: &Point3<f64>, radius: f64) -> Option<(usize, f64)> {
        self.nearest_within_hint(q, radius, None)
    }

    /// The same, starting from a guess (e.g. the previous iteration's match): a guess within
    /// `radius` bounds the search and starts it at its leaf (`search_up`), so the answer is
    /// exactly that of `nearest_within`.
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
                self.search_up(&q, self.leaf[k as usize], &mut best);
                return Some((best.0 as usize, best.1));
            }
        }
        let g = root.gap2(&q);
        if g <= best.1 {
            self.search(&q, 0, g, &mut best);
        }
        (best.0 != u32::MAX).then_some((best.0 as usize, best.1))
    }

    /// `nearest_within` for a query point whose last match `track` holds (`Track::default()`
    /// before its first), which then holds this one's. The answer is exactly the exhaustive
    /// search's: the kept match is returned without a search only when the query lies nearer
    /// to it, by `TRACK_MARGIN`, than the last search's bound less how far the query moved
    /// allows any other point to be (the triangle inequality); otherwise the search runs from
    /// it (`search_up`), finding the nearest and the next nearest within `radius`.
    pub fn nearest_within_tracked(
        &self,
        q: &Point3<f64>,
        radius: f64,
        track: &mut Track,
    ) -> Option<(usize, f64)> {
        let root = self.nodes.first()?;
        if q.coords.iter().any(|v| v.is_nan()) {
            return None;
        }
        let q = [q.x, q.y, q.z];
        let radius2 = radius * radius;
        // The kept point's slot and squared distance to q.
        let kept = self.slot.get(track.index as usize).map(|&k| {
            let k = k as usize;
            (k, self.dist2(k, &q))
        });
        if let Some((_, d)) = kept {
            let moved = ((q[0] - track.at[0]).powi(2)
                + (q[1] - track.at[1]).powi(2)
                + (q[2] - track.at[2]).powi(2))
            .sqrt();
            // Every other point lies at least `other - moved` from q.
            let clear = track.other - moved - TRACK_MARGIN;
            if d <= radius2 && clear > 0.0 && d < clear * clear {
                return Some((track.index as usize, d));
            }
        }
        let mut best = Two {
            nearest: (u32::MAX, radius2),
            other: radius2,
        };
        match kept {
            Some((k, d)) if d <= radius2 => {
                best.nearest = (track.index, d);
                self.search_up(&q, self.leaf[k], &mut best);
            }
            _ => {
                let g = root.gap2(&q);
                if g <= best.bound() {
                    self.search(&q, 0, g, &mut best);
                }
            }
        }
        let (i, d) = best.nearest;
        // Nothing within the radius: every point lies beyond it, the kept one too, which stays
        // as the next search's guess.
        *track = Track {
            at: q,
            index: if i == u32::MAX { track.index } else { i },
            other: best.other.sqrt(),
        };
        (i != u32::MAX).then_some((i as usize, d))
    }

    /// Every point within `radius` of `q` into `out` (original index, squared distance; in no
    /// particular order), searched from the leaf of point `near` (an original index, e.g. q's
    /// nearest) up, so a small ball near it costs a few leaves. Nothing for a NaN query or an
    /// index out of range.
    pub fn within_from(
        &self,
        q: &Point3<f64>,
        radius: f64,
        near: usize,
        out: &mut Vec<(u32, f64)>,
    ) {
        out.clear();
        let Some(&k) = self.slot.get(near) else {
            return;
        };
        if q.coords.iter().any(|v| v.is_nan()) {
            return;
        }
        let mut within = Within {
            radius2: radius * radius,
            out,
        };
        self.search_up(&[q.x, q.y, q.z], self.leaf[k as usize], &mut within);
    }

    /// From the leaf of the best so far up: the leaf, then at each split the other child
    /// (when its box is not farther than the best), until the node's cell holds every point
    /// as near as the best: nothing outside it can be, so the answer is the exhaustive
    /// search's. A guess near the answer ends in its leaf or a few levels up.
    fn search_up<B: Best>(&self, q: &[f64; 3], leaf: u32, best: &mut B) {
        let n = &self.nodes[leaf as usize];
        self.scan((n.a & !LEAF_FLAG) as usize, n.b as usize, q, best);
        let mut node = leaf;
        while !self.cells[node as usize].holds(q, best.bound()) {
            let parent = self.up[node as usize];
            if parent == NONE {
                break;
            }
            let other = if node == parent + 1 {
                self.nodes[parent as usize].b
            } else {
                parent + 1
            };
            let g = self.nodes[other as usize].gap2(q);
            if g <= best.bound() {
                self.search(q, other, g, best);
            }
            node = parent;
        }
    }

    #[inline]
    fn dist2(&self, k: usize, q: &[f64; 3]) -> f64 {
        let [x, y, z] = &self.xyz;
        (x[k] - q[0]).powi(2) + (y[k] - q[1]).powi(2) + (z[k] - q[2]).powi(2)
    }

    /// Depth first from `start` (at squared distance `start_gap`), the nearer child's box
    /// first; a box farther than the best found by then is skipped (no point in it can be
    /// nearer), so the answer is exactly the exhaustive search's over `start`'s points.
    fn search<B: Best>(&self, q: &[f64; 3], start: u32, start_gap: f64, best: &mut B) {
        let mut stack = [(0u32, 0.0f64); STACK];
        stack[0] = (start, start_gap);
        let mut top = 1;
        while top > 0 {
            top -= 1;
            let (mut node, gap) = stack[top];
            if gap > best.bound() {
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
                if gn > best.bound() {
                    break;
                }
                debug_assert!(top < STACK);
                if gf <= best.bound() && top < STACK {
                    stack[top] = (far, gf);
                    top += 1;
                }
                node = near;
            }
        }
    }

    /// The leaf's points `start..end` against the best so far.
    #[inline]
    fn scan<B: Best>(&self, start: usize, end: usize, q: &[f64; 3], best: &mut B) {
        for k in start..end {
            best.offer(self.index[k], self.dist2(k, q));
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

/// Sizes the tracks of `points` query points for `KdTree::nearest_within_tracked`: none kept
/// when they were kept for another number of points.
pub fn keep_tracks(tracks: &mut Vec<Track>, points: usize) {
    if tracks.len() != points {
        *tracks = vec![Track::default(); points];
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
        a: dim as u32,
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

    /// The exhaustive search: the first of the nearest points within `radius`.
    fn brute_force(pts: &[Point3<f64>], q: &Point3<f64>, radius: f64) -> Option<(usize, f64)> {
        pts.iter()
            .enumerate()
            .map(|(i, p)| (i, (p - q).norm_squared()))
            .filter(|(_, d)| *d <= radius * radius)
            .min_by(|a, b| a.1.total_cmp(&b.1))
    }

    /// `within_from` finds exactly the points the exhaustive search finds, from any start,
    /// the ball's edge and lattice points (many at one distance) among them.
    #[test]
    fn within_from_matches_brute_force() {
        let mut r = Rng::new(11);
        let mut pts: Vec<Point3<f64>> = (0..2000)
            .map(|_| Point3::new(r.uniform(), r.uniform(), r.uniform() * 0.2))
            .collect();
        pts.extend(
            (0..400).map(|i| Point3::new((i % 20) as f64 * 0.01, (i / 20) as f64 * 0.01, 0.5)),
        );
        let t = KdTree::new(&pts);
        let mut out = Vec::new();
        for k in 0..600 {
            let q = if k % 3 == 0 {
                Point3::new(r.below(20) as f64 * 0.01, r.below(20) as f64 * 0.01, 0.5)
            } else {
                Point3::new(r.uniform() * 1.2 - 0.1, r.uniform(), r.uniform() * 0.6)
            };
            let radius = [0.0, 0.01, 0.03, 0.2][k % 4];
            let start = r.below(pts.len());
            t.within_from(&q, radius, start, &mut out);
            let mut got: Vec<u32> = out.iter().map(|&(i, _)| i).collect();
            got.sort_unstable();
            let want: Vec<u32> = (0..pts.len() as u32)
                .filter(|&i| (pts[i as usize] - q).norm_squared() <= radius * radius)
                .collect();
            assert_eq!(got, want, "query {q} radius {radius} from {start}");
            for &(i, d) in &out {
                assert_eq!(d, (pts[i as usize] - q).norm_squared());
            }
        }
        t.within_from(&Point3::new(f64::NAN, 0.0, 0.0), 1.0, 0, &mut out);
        assert!(out.is_empty());
        t.within_from(&Point3::origin(), 1.0, pts.len(), &mut out);
        assert!(out.is_empty());
    }

    #[test]
    fn matches_brute_force() {
        let mut r = Rng::new(5);
        let pts: Vec<Point3<f64>> = (0..3000)
            .map(|_| Point3::new(r.uniform(), r.uniform(), r.uniform() * 0.2))
            .collect();
        let t = KdTree::new(&pts);
        for _ in 0..500 {
            let q = Point3::new(r.uniform() * 1.2 - 0.1, r.uniform(), r.uniform() * 0.3);
            let brute = brute_force(&pts, &q, 0.05);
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
    /// planes (the lattice's step a power of two, so half-way points and their distances are
    /// exact: a tie with a point on a cell's face at the best distance is a tie).  The answer
    /// is the lowest index among the nearest, as the exhaustive search's.
    #[test]
    fn ties_go_to_the_lowest_index_as_in_brute_force() {
        let mut r = Rng::new(7);
        let mut pts: Vec<Point3<f64>> = (0..1500)
            .map(|_| {
                let c = |r: &mut Rng| r.below(8) as f64 / 128.0;
                Point3::new(c(&mut r), c(&mut r), c(&mut r))
            })
            .collect();
        pts.extend(pts.clone());
        let t = KdTree::new(&pts);
        for _ in 0..2000 {
            // Queries on the lattice, half-way between its points, or anywhere.
            let h = 1.0 / 256.0;
            let mut axis = nalgebra::Vector3::zeros();
            axis[r.below(3)] = h;
            let q = match r.below(4) {
                0 => pts[r.below(pts.len())],
                1 => Point3::new(h, 3.0 * h, 5.0 * h) + pts[r.below(pts.len())].coords,
                2 => pts[r.below(pts.len())] + axis,
                _ => Point3::new(r.uniform(), r.uniform(), r.uniform()) * 0.064,
            };
            let radius = [0.004, 0.0087, 0.03][r.below(3)];
            let brute = brute_force(&pts, &q, radius);
            let found = t.nearest_within(&q, radius);
            assert_eq!(found.map(|f| f.0), brute.map(|b| b.0), "query {q:?}");
            // Guesses anywhere, at the answer, and at the answer of a query nearby (the
            // kept match of a point that moved a little).
            let near = Point3::new(r.normal(), r.normal(), r.normal()) * 0.005 + q.coords;
            let hints = [
                Some(r.below(pts.len())),
                brute.map(|b| b.0),
                t.nearest_within(&near, 0.03).map(|f| f.0),
            ];
            for hint in hints {
                assert_eq!(
                    t.nearest_within_hint(&q, radius, hint).map(|f| f.0),
                    brute.map(|b| b.0),
                    "query {q:?}, guess {hint:?}"
                );
            }
            // Tracked from the query nearby, then asked again at the same point (not moved:
            // a tie must still not be kept without a search).
            let mut track = Track::default();
            t.nearest_within_tracked(&near, 0.03, &mut track);
            for _ in 0..2 {
                assert_eq!(
                    t.nearest_within_tracked(&q, radius, &mut track)
                        .map(|f| f.0),
                    brute.map(|b| b.0),
                    "query {q:?}, tracked from {near:?}"
                );
            }
        }
    }

    /// 6000 points on two noisy (0.2 mm) 0.3 m squares meeting at an edge along x: leaf boxes
    /// flat, as on a scanned surface.
    fn two_planes(r: &mut Rng) -> Vec<Point3<f64>> {
        (0..6000)
            .map(|i| {
                let (u, v, e) = (r.uniform(), r.uniform(), r.normal() * 2e-4);
                if i % 2 == 0 {
                    Point3::new(u * 0.3, v * 0.3, e)
                } else {
                    Point3::new(u * 0.3, e, v * 0.3)
                }
            })
            .collect()
    }

    /// Points on two noisy planes meeting at an edge, a query wandering off them by steps from
    /// 1e-7 m (an ICP near convergence: its track is kept without a search) to 5 mm, its
    /// track now and then replaced by a guess anywhere: every answer and distance is the
    /// exhaustive search's.
    #[test]
    fn a_tracked_search_is_exhaustive() {
        let mut r = Rng::new(13);
        let pts = two_planes(&mut r);
        let t = KdTree::new(&pts);
        let mut track = Track::default();
        let mut q = Point3::new(0.1, 0.02, 0.003);
        for _ in 0..20_000 {
            let step = [1e-7, 1e-5, 1e-4, 1e-3, 5e-3][r.below(5)];
            q += nalgebra::Vector3::new(r.normal(), r.normal(), r.normal()) * step;
            q = q.map(|c| c.clamp(-0.02, 0.32));
            if r.below(100) == 0 {
                track = Track::guess(r.below(pts.len()));
            }
            let radius = [0.002, 0.01, 0.05][r.below(3)];
            let brute = brute_force(&pts, &q, radius);
            assert_eq!(t.nearest_within_tracked(&q, radius, &mut track), brute);
        }
        // Not a number, an empty tree: nothing, and the track survives.
        assert!(t
            .nearest_within_tracked(&Point3::new(f64::NAN, 0.0, 0.0), 1.0, &mut track)
            .is_none());
        assert_eq!(
            t.nearest_within_tracked(&q, 0.05, &mut track),
            brute_force(&pts, &q, 0.05)
        );
        assert!(KdTree::new(&[])
            .nearest_within_tracked(&q, 1.0, &mut Track::default())
            .is_none());
    }

    /// Points on two noisy planes meeting at an edge (leaf boxes flat, as on a scanned
    /// surface), queries off them, each from the match of the query before it on a path:
    /// the guided search gives the exhaustive search's answer and distance.
    #[test]
    fn a_guided_search_along_a_path_is_exhaustive() {
        let mut r = Rng::new(11);
        let pts = two_planes(&mut r);
        let t = KdTree::new(&pts);
        let mut kept = NO_MATCH;
        let mut q = Point3::new(0.01, 0.01, 0.002);
        for _ in 0..3000 {
            q += nalgebra::Vector3::new(r.normal(), r.normal(), r.normal()) * 0.004;
            q = q.map(|c| c.clamp(-0.02, 0.32));
            let radius = [0.002, 0.01, 0.05][r.below(3)];
            let brute = brute_force(&pts, &q, radius);
            assert_eq!(t.nearest_within_kept(&q, radius, &mut kept), brute);
            if let Some((i, _)) = brute {
                assert_eq!(kept as usize, i);
            }
        }
    }
}

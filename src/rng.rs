//! A small seeded generator (xoshiro256** seeded through SplitMix64): every random choice in
//! Hydra comes from one of these, so a seed fixes the result bit for bit across platforms and
//! dependency upgrades.

/// The random streams of a seed (`Rng::stream(seed, tag)`), one per sub-task, so that a
/// choice in one never shifts the draws of another.
pub mod stream {
    /// The registration's hypotheses (every caller of `register` on a recording uses it, so
    /// they agree with `hydra offline`).
    pub const REGISTER: u64 = 2;
    /// `hydra crossval`'s random subsets.
    pub const SUBSETS: u64 = 3;
    /// The simulated cell: camera pose, clutter, the sim node's start pose.
    pub const CELL: u64 = 7;
    /// The simulated cell's further fixed cameras (`[[cameras]]`), so the first camera's
    /// draws stay as they were.
    pub const MORE_CAMERAS: u64 = 11;
    /// The live session's pose candidates.
    pub const PLAN: u64 = 31;
    /// One configuration's sub-sample of observed points: this plus the configuration's index.
    pub const OBSERVE: u64 = 1000;
}

#[derive(Clone, Debug)]
pub struct Rng {
    s: [u64; 4],
}

impl Rng {
    pub fn new(seed: u64) -> Self {
        let mut x = seed;
        let mut next = || {
            x = x.wrapping_add(0x9E37_79B9_7F4A_7C15);
            let mut z = x;
            z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
            z ^ (z >> 31)
        };
        Self {
            s: [next(), next(), next(), next()],
        }
    }

    /// The stream `tag` of a seed: each sub-task (mesh sampling, one configuration's sub-sample,
    /// hypotheses) draws from its own, so choosing other configurations does not shift the rest.
    pub fn stream(seed: u64, tag: u64) -> Self {
        Rng::new(Rng::new(seed).next_u64() ^ tag.wrapping_mul(0xD1B5_4A32_D192_ED03))
    }

    /// An independent stream for a sub-task, so adding draws in one place does not shift another.
    pub fn fork(&mut self, tag: u64) -> Self {
        Rng::new(self.next_u64() ^ tag.wrapping_mul(0x9E37_79B9_7F4A_7C15))
    }

    pub fn next_u64(&mut self) -> u64 {
        let r = self.s[1].wrapping_mul(5).rotate_left(7).wrapping_mul(9);
        let t = self.s[1] << 17;
        self.s[2] ^= self.s[0];
        self.s[3] ^= self.s[1];
        self.s[1] ^= self.s[2];
        self.s[0] ^= self.s[3];
        self.s[2] ^= t;
        self.s[3] = self.s[3].rotate_left(45);
        r
    }

    /// Uniform in [0, 1).
    pub fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    /// Uniform in [0, n).
    pub fn below(&mut self, n: usize) -> usize {
        ((self.next_u64() as u128 * n as u128) >> 64) as usize
    }

    /// Standard normal (Box-Muller).
    pub fn normal(&mut self) -> f64 {
        let u1 = 1.0 - self.uniform();
        let u2 = self.uniform();
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    }

    /// `k` distinct indices of `0..n` in increasing order (all of them if k >= n).
    pub fn subset(&mut self, n: usize, k: usize) -> Vec<usize> {
        if k >= n {
            return (0..n).collect();
        }
        let mut idx: Vec<usize> = (0..n).collect();
        for i in 0..k {
            let j = i + self.below(n - i);
            idx.swap(i, j);
        }
        idx.truncate(k);
        idx.sort_unstable();
        idx
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn deterministic_and_in_range() {
        let mut a = Rng::new(7);
        let mut b = Rng::new(7);
        for _ in 0..100 {
            assert_eq!(a.next_u64(), b.next_u64());
        }
        let mut r = Rng::new(1);
        let mean: f64 = (0..10000).map(|_| r.uniform()).sum::<f64>() / 10000.0;
        assert!((mean - 0.5).abs() < 0.02);
        let s = r.subset(100, 10);
        assert_eq!(s.len(), 10);
        assert!(s.windows(2).all(|w| w[0] < w[1]) && s[9] < 100);
        assert!((0..1000).all(|_| r.below(3) < 3));
    }
}

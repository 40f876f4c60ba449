//! Robust weights: Huber (paper eq. 12) with the scale from the median absolute deviation (eq. 13).

/// The Huber tuning constant for 95 % efficiency under Gaussian noise: κ = 1.345 σ.
pub const HUBER_K: f64 = 1.345;

fn median_in_place(v: &mut [f64]) -> f64 {
    let n = v.len();
    if n == 0 {
        return 0.0;
    }
    let (_, &mut hi, _) = v.select_nth_unstable_by(n / 2, f64::total_cmp);
    if n % 2 == 1 {
        hi
    } else {
        let lo = v[..n / 2].iter().copied().fold(f64::NEG_INFINITY, f64::max);
        0.5 * (lo + hi)
    }
}

/// σ ≈ median(|b - median(b)|) / 0.6745 (eq. 13), never below `floor` so κ never reaches 0.
pub fn mad_sigma(residuals: &[f64], floor: f64) -> f64 {
    let mut v = residuals.to_vec();
    let med = median_in_place(&mut v);
    for x in v.iter_mut() {
        *x = (*x - med).abs();
    }
    (median_in_place(&mut v) / 0.6745).max(floor)
}

/// w = 1 if |b| <= κ, else κ / |b| (eq. 12).
#[inline]
pub fn huber_weight(b: f64, kappa: f64) -> f64 {
    let a = b.abs();
    if a <= kappa {
        1.0
    } else {
        kappa / a
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mad_of_known_data() {
        // median 3, deviations 2 1 0 1 2 96 -> median 1.5
        assert!((mad_sigma(&[1.0, 2.0, 3.0, 4.0, 5.0, 99.0], 0.0) - 1.5 / 0.6745).abs() < 1e-12);
        assert_eq!(mad_sigma(&[0.0; 10], 1e-4), 1e-4);
        assert_eq!(huber_weight(0.5, 1.0), 1.0);
        assert_eq!(huber_weight(-4.0, 1.0), 0.25);
    }
}

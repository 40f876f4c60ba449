//! Config values checked at load: each within its bounds, or an error naming its key (the
//! dotted name in the config file, e.g. `sim.width`).

/// `v` finite and within [lo, hi].
pub fn within(key: &str, v: f64, lo: f64, hi: f64) -> Result<(), String> {
    if v.is_finite() && v >= lo && v <= hi {
        Ok(())
    } else {
        Err(format!("`{key}` is {v:?}: must be within [{lo}, {hi}]"))
    }
}

/// A range [low, high]: both ends `within` [lo, hi], low at most high.
pub fn range(key: &str, r: [f64; 2], lo: f64, hi: f64) -> Result<(), String> {
    within(key, r[0], lo, hi)?;
    within(key, r[1], lo, hi)?;
    if r[0] > r[1] {
        return Err(format!("`{key}` is {r:?}: low above high"));
    }
    Ok(())
}

/// A count within [lo, hi].
pub fn count(key: &str, v: usize, lo: usize, hi: usize) -> Result<(), String> {
    if v >= lo && v <= hi {
        Ok(())
    } else {
        Err(format!("`{key}` is {v}: must be within [{lo}, {hi}]"))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bounds_name_the_key_and_refuse_what_is_not_a_number() {
        assert!(within("a.b", 0.5, 0.0, 1.0).is_ok());
        for bad in [f64::NAN, f64::INFINITY, -1.0, 2.0] {
            assert!(within("a.b", bad, 0.0, 1.0).unwrap_err().contains("`a.b`"));
        }
        assert!(range("r", [0.2, 0.1], 0.0, 1.0)
            .unwrap_err()
            .contains("low above high"));
        assert!(range("r", [0.1, 0.1], 0.0, 1.0).is_ok());
        assert!(count("n", 0, 1, 3).unwrap_err().contains("`n` is 0"));
        assert!(count("n", 3, 1, 3).is_ok());
    }
}

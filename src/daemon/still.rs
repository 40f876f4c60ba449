//! When the daemon may take a frame as showing the arm where its joint states say: the arm
//! held still over it.

use drivers::msg::{JointState, Time};

/// The arm held still over the frames: the joint states before and after them both at rest
/// (every reported velocity within `v`; a driver may report none) at the same positions (within
/// what `v` allows over the time between them, and 1e-4 for encoder noise), the later one a new
/// state, and every frame stamped after the earlier one. A frame taken while the arm moved,
/// however late it arrives, is never checked against (or kept at) where the arm then rested.
pub fn held_still(before: &JointState, after: &JointState, frames: &[Time], v: f64) -> bool {
    let resting = |js: &JointState| js.velocity.iter().all(|x| x.abs() <= v);
    let (t0, t1) = (
        before.header.stamp.as_secs_f64(),
        after.header.stamp.as_secs_f64(),
    );
    let allowed = v * (t1 - t0) + 1e-4;
    resting(before)
        && resting(after)
        && t1 > t0
        && before.name == after.name
        && before.position.len() == after.position.len()
        && before
            .position
            .iter()
            .zip(&after.position)
            .all(|(a, b)| (a - b).abs() <= allowed)
        && frames.iter().all(|f| f.as_secs_f64() >= t0)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn state(t: f64, q: &[f64], v: &[f64]) -> JointState {
        let mut js = JointState::default();
        js.header.stamp = Time::from_nanos((t * 1e9) as i64);
        js.name = (0..q.len()).map(|k| format!("j{k}")).collect();
        js.position = q.to_vec();
        js.velocity = v.to_vec();
        js
    }

    fn at(t: f64) -> Time {
        Time::from_nanos((t * 1e9) as i64)
    }

    #[test]
    fn a_frame_between_two_still_states_at_one_place_is_held_still() {
        let (a, b) = (
            state(10.0, &[0.1, 0.2], &[0.0, 0.001]),
            state(10.2, &[0.1, 0.2], &[0.0, 0.0]),
        );
        assert!(held_still(&a, &b, &[at(10.1)], 0.005));
        // Without velocities the unchanged positions say it.
        let (a, b) = (state(10.0, &[0.1, 0.2], &[]), state(10.2, &[0.1, 0.2], &[]));
        assert!(held_still(&a, &b, &[at(10.1), at(10.15)], 0.005));
        // Encoder noise is not motion.
        let b = state(10.2, &[0.1 + 5e-5, 0.2], &[]);
        assert!(held_still(&a, &b, &[at(10.1)], 0.005));
    }

    #[test]
    fn motion_before_during_or_after_the_frame_is_not() {
        let still = state(10.0, &[0.1, 0.2], &[0.0, 0.0]);
        // A frame taken before the first state (it arrived late: the arm may have moved).
        assert!(!held_still(
            &still,
            &state(10.2, &[0.1, 0.2], &[0.0, 0.0]),
            &[at(9.9)],
            0.005
        ));
        // One of several cameras' frames is old.
        assert!(!held_still(
            &still,
            &state(10.2, &[0.1, 0.2], &[0.0, 0.0]),
            &[at(10.1), at(9.95)],
            0.005
        ));
        // Moving at either end.
        assert!(!held_still(
            &state(10.0, &[0.1, 0.2], &[0.0, 0.3]),
            &state(10.2, &[0.1, 0.2], &[0.0, 0.0]),
            &[at(10.1)],
            0.005
        ));
        assert!(!held_still(
            &still,
            &state(10.2, &[0.1, 0.2], &[-0.3, 0.0]),
            &[at(10.1)],
            0.005
        ));
        // A driver without velocities: it moved between the states.
        let (a, b) = (
            state(10.0, &[0.1, 0.2], &[]),
            state(10.2, &[0.1, 0.25], &[]),
        );
        assert!(!held_still(&a, &b, &[at(10.1)], 0.005));
        // Still at both ends but elsewhere: it moved and stopped in between (velocities
        // sampled at rest miss that).
        assert!(!held_still(
            &still,
            &state(10.2, &[0.1, 0.21], &[0.0, 0.0]),
            &[at(10.1)],
            0.005
        ));
    }

    #[test]
    fn what_cannot_show_stillness_is_not_taken_for_it() {
        let a = state(10.0, &[0.1, 0.2], &[]);
        // The same state twice: nothing is known about the time between.
        assert!(!held_still(&a, &a, &[at(10.1)], 0.005));
        // Different joints, or a different count of positions.
        let mut b = state(10.2, &[0.1, 0.2], &[]);
        b.name[1] = "other".into();
        assert!(!held_still(&a, &b, &[at(10.1)], 0.005));
        assert!(!held_still(
            &a,
            &state(10.2, &[0.1], &[]),
            &[at(10.1)],
            0.005
        ));
        // A non-finite position or velocity is never still.
        assert!(!held_still(
            &a,
            &state(10.2, &[0.1, f64::NAN], &[]),
            &[at(10.1)],
            0.005
        ));
        assert!(!held_still(
            &state(10.0, &[0.1, 0.2], &[f64::NAN, 0.0]),
            &state(10.2, &[0.1, 0.2], &[]),
            &[at(10.1)],
            0.005
        ));
    }
}

//! When the daemon may take a frame as showing the arm where its joint states say: the arm
//! held still over it.

use drivers::msg::{JointState, Time};

/// The arm held still over the frames: the joint states before and after them both at rest
/// (every reported velocity within `v`; a driver may report none) at the same positions (within
/// what `v` allows over the time between them, and 1e-4 for encoder noise), the later one a new
/// state, and every frame stamped at or after `since` (when the arm was first seen still
/// there: `before`'s stamp, or earlier when the steps before saw it still at the same place).
/// A frame taken while the arm moved, however late it arrives, is never checked against (or
/// kept at) where the arm then rested; one taken while it rested there counts even when it
/// arrives after the next joint state (a camera's latency).
pub fn held_still(
    before: &JointState,
    after: &JointState,
    frames: &[Time],
    since: Time,
    v: f64,
) -> bool {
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
        && since.as_secs_f64() <= t0
        && frames
            .iter()
            .all(|f| f.as_secs_f64() >= since.as_secs_f64())
}

/// Where the steps have seen the arm still: since when (the earliest joint state's stamp of
/// the stretch) and at which positions.
#[derive(Default)]
pub struct Stillness {
    seen: Option<(Time, Vec<f64>)>,
}

impl Stillness {
    /// The stamp the arm has been seen still since, `before` being the step's first joint
    /// state: an earlier stretch's start when the last step saw it still at the same
    /// positions (within 1e-4), else `before`'s own stamp.
    pub fn since(&self, before: &JointState) -> Time {
        match &self.seen {
            Some((t, q))
                if q.len() == before.position.len()
                    && q.iter()
                        .zip(&before.position)
                        .all(|(a, b)| (a - b).abs() <= 1e-4) =>
            {
                *t
            }
            _ => before.header.stamp,
        }
    }

    /// The step's verdict: still since `since` at `before`'s positions, or not still.
    pub fn update(&mut self, still: bool, since: Time, before: &JointState) {
        self.seen = still.then(|| (since, before.position.clone()));
    }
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
        assert!(held_still(&a, &b, &[at(10.1)], a.header.stamp, 0.005));
        // Without velocities the unchanged positions say it.
        let (a, b) = (state(10.0, &[0.1, 0.2], &[]), state(10.2, &[0.1, 0.2], &[]));
        assert!(held_still(
            &a,
            &b,
            &[at(10.1), at(10.15)],
            a.header.stamp,
            0.005
        ));
        // Encoder noise is not motion.
        let b = state(10.2, &[0.1 + 5e-5, 0.2], &[]);
        assert!(held_still(&a, &b, &[at(10.1)], a.header.stamp, 0.005));
    }

    #[test]
    fn motion_before_during_or_after_the_frame_is_not() {
        let still = state(10.0, &[0.1, 0.2], &[0.0, 0.0]);
        // A frame taken before the first state (it arrived late: the arm may have moved).
        assert!(!held_still(
            &still,
            &state(10.2, &[0.1, 0.2], &[0.0, 0.0]),
            &[at(9.9)],
            still.header.stamp,
            0.005
        ));
        // One of several cameras' frames is old.
        assert!(!held_still(
            &still,
            &state(10.2, &[0.1, 0.2], &[0.0, 0.0]),
            &[at(10.1), at(9.95)],
            still.header.stamp,
            0.005
        ));
        // Moving at either end.
        assert!(!held_still(
            &state(10.0, &[0.1, 0.2], &[0.0, 0.3]),
            &state(10.2, &[0.1, 0.2], &[0.0, 0.0]),
            &[at(10.1)],
            at(10.0),
            0.005
        ));
        assert!(!held_still(
            &still,
            &state(10.2, &[0.1, 0.2], &[-0.3, 0.0]),
            &[at(10.1)],
            at(10.0),
            0.005
        ));
        // A driver without velocities: it moved between the states.
        let (a, b) = (
            state(10.0, &[0.1, 0.2], &[]),
            state(10.2, &[0.1, 0.25], &[]),
        );
        assert!(!held_still(&a, &b, &[at(10.1)], a.header.stamp, 0.005));
        // Still at both ends but elsewhere: it moved and stopped in between (velocities
        // sampled at rest miss that).
        assert!(!held_still(
            &still,
            &state(10.2, &[0.1, 0.21], &[0.0, 0.0]),
            &[at(10.1)],
            at(10.0),
            0.005
        ));
    }

    #[test]
    fn a_late_frame_counts_when_the_arm_was_seen_still_there_before_it() {
        let a = state(10.0, &[0.1, 0.2], &[0.0, 0.0]);
        let b = state(10.2, &[0.1, 0.2], &[0.0, 0.0]);
        let mut seen = Stillness::default();
        // First step: still since its own first state; a frame from before it does not count.
        let since = seen.since(&a);
        assert_eq!(since, a.header.stamp);
        assert!(!held_still(&a, &b, &[at(9.9)], since, 0.005));
        seen.update(held_still(&a, &b, &[at(10.1)], since, 0.005), since, &a);
        // Next step at the same place: a frame taken (9.9 s < 10.5 s) while it already rested
        // there counts; one taken before the stretch began (9.8 s) does not.
        let (c, d) = (
            state(10.5, &[0.1, 0.2], &[0.0, 0.0]),
            state(10.7, &[0.1, 0.2], &[0.0, 0.0]),
        );
        let since = seen.since(&c);
        assert_eq!(since, a.header.stamp);
        assert!(held_still(&c, &d, &[at(10.05)], since, 0.005));
        assert!(!held_still(&c, &d, &[at(9.8)], since, 0.005));
        // Elsewhere, or after a step that saw motion: still only since the step's own state.
        assert_eq!(seen.since(&state(10.5, &[0.1, 0.3], &[])), at(10.5));
        seen.update(false, since, &c);
        assert_eq!(seen.since(&c), c.header.stamp);
        // A `since` after the first state is no answer.
        assert!(!held_still(&a, &b, &[at(10.1)], at(10.05), 0.005));
    }

    #[test]
    fn what_cannot_show_stillness_is_not_taken_for_it() {
        let a = state(10.0, &[0.1, 0.2], &[]);
        // The same state twice: nothing is known about the time between.
        assert!(!held_still(&a, &a, &[at(10.1)], a.header.stamp, 0.005));
        // Different joints, or a different count of positions.
        let mut b = state(10.2, &[0.1, 0.2], &[]);
        b.name[1] = "other".into();
        assert!(!held_still(&a, &b, &[at(10.1)], a.header.stamp, 0.005));
        assert!(!held_still(
            &a,
            &state(10.2, &[0.1], &[]),
            &[at(10.1)],
            at(10.0),
            0.005
        ));
        // A non-finite position or velocity is never still.
        assert!(!held_still(
            &a,
            &state(10.2, &[0.1, f64::NAN], &[]),
            &[at(10.1)],
            at(10.0),
            0.005
        ));
        assert!(!held_still(
            &state(10.0, &[0.1, 0.2], &[f64::NAN, 0.0]),
            &state(10.2, &[0.1, 0.2], &[]),
            &[at(10.1)],
            at(10.0),
            0.005
        ));
    }
}

//! "Camera moved" decided robustly: each check is flagged when its displacement exceeds the
//! threshold (for a fixed camera the robot check decides, the background check only when the
//! robot check is inconclusive, e.g. the arm is hidden; for a camera on a link, whose view of
//! the robot is a small part of it, seen close, the robot and the scene check must agree where
//! both are conclusive); the camera counts as moved once `trigger` of the last `window`
//! conclusive checks are flagged, and as steady again only after a whole window without a
//! flag (hysteresis).

use std::collections::VecDeque;

use super::drift::DriftCheck;

#[derive(Clone, Debug)]
pub struct Monitor {
    window: usize,
    trigger: usize,
    threshold_mm: f64,
    /// The background check is noisier (far, flat surfaces): its own threshold.
    pub background_threshold_mm: f64,
    /// A check is flagged only when every conclusive statistic is (a camera on a link).
    pub agree: bool,
    recent: VecDeque<bool>,
    pub moved: bool,
}

#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Verdict {
    Steady,
    Moved,
    Inconclusive,
}

impl Monitor {
    pub fn new(window: usize, trigger: usize, threshold_mm: f64) -> Self {
        Self {
            window: window.max(1),
            trigger: trigger.clamp(1, window.max(1)),
            threshold_mm,
            background_threshold_mm: 3.0 * threshold_mm,
            agree: false,
            recent: VecDeque::new(),
            moved: false,
        }
    }

    /// One check; returns the flag it counted as, if any.
    pub fn update(
        &mut self,
        robot: Option<&DriftCheck>,
        background: Option<&DriftCheck>,
    ) -> Verdict {
        let r = robot
            .filter(|r| r.conclusive)
            .map(|r| r.displacement_mm > self.threshold_mm);
        let b = background
            .filter(|b| b.conclusive)
            .map(|b| b.displacement_mm > self.background_threshold_mm);
        let flag = match (r, b) {
            (Some(r), Some(b)) if self.agree => Some(r && b),
            (Some(r), _) => Some(r),
            (None, b) => b,
        };
        let Some(f) = flag else {
            return Verdict::Inconclusive;
        };
        self.recent.push_back(f);
        if self.recent.len() > self.window {
            self.recent.pop_front();
        }
        let flagged = self.recent.iter().filter(|&&x| x).count();
        if flagged >= self.trigger {
            self.moved = true;
        } else if flagged == 0 && self.recent.len() == self.window {
            self.moved = false;
        }
        if f {
            Verdict::Moved
        } else {
            Verdict::Steady
        }
    }

    pub fn reset(&mut self) {
        self.recent.clear();
        self.moved = false;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn c(mm: f64) -> DriftCheck {
        DriftCheck {
            displacement_mm: mm,
            matched: 1000,
            conclusive: true,
            ..Default::default()
        }
    }

    #[test]
    fn needs_several_flags_and_a_quiet_window_to_clear() {
        let mut m = Monitor::new(5, 3, 2.0);
        m.update(Some(&c(5.0)), None);
        m.update(Some(&c(0.1)), None);
        m.update(Some(&c(5.0)), None);
        assert!(!m.moved, "two flags of five are not a move");
        m.update(Some(&c(5.0)), None);
        assert!(m.moved);
        for _ in 0..4 {
            m.update(Some(&c(0.1)), None);
            assert!(m.moved, "hysteresis");
        }
        m.update(Some(&c(0.1)), None);
        assert!(!m.moved);
        // A hidden robot defers to the background; nothing conclusive counts for nothing.
        let hidden = DriftCheck {
            matched: 3,
            ..Default::default()
        };
        assert_eq!(m.update(Some(&hidden), Some(&c(9.0))), Verdict::Moved);
        assert_eq!(m.update(Some(&hidden), Some(&c(3.0))), Verdict::Steady);
        assert_eq!(m.update(Some(&hidden), None), Verdict::Inconclusive);
    }

    /// A camera on a link: a flag needs both conclusive statistics over their thresholds (a
    /// noisy robot check alone, or a changed scene alone, is no move); one conclusive alone
    /// decides.
    #[test]
    fn on_a_link_the_robot_and_the_scene_must_agree() {
        let mut m = Monitor::new(5, 3, 1.5);
        m.background_threshold_mm = 1.5;
        m.agree = true;
        let hidden = DriftCheck::default();
        assert_eq!(m.update(Some(&c(2.0)), Some(&c(0.3))), Verdict::Steady);
        assert_eq!(m.update(Some(&c(0.3)), Some(&c(4.0))), Verdict::Steady);
        assert_eq!(m.update(Some(&c(2.0)), Some(&c(4.0))), Verdict::Moved);
        assert_eq!(m.update(Some(&c(2.0)), Some(&hidden)), Verdict::Moved);
        assert_eq!(m.update(Some(&hidden), Some(&c(4.0))), Verdict::Moved);
        assert!(m.moved);
        assert_eq!(
            m.update(Some(&hidden), Some(&hidden)),
            Verdict::Inconclusive
        );
        // The same checks for a fixed camera: the robot's decides.
        let mut f = Monitor::new(5, 3, 1.5);
        assert_eq!(f.update(Some(&c(2.0)), Some(&c(0.3))), Verdict::Moved);
        assert_eq!(f.update(Some(&c(0.3)), Some(&c(40.0))), Verdict::Steady);
    }
}

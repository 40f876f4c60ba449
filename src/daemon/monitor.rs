//! "Camera moved" decided robustly: each check is flagged when its displacement exceeds the
//! threshold (the robot check decides; the background check only when the robot check is
//! inconclusive, e.g. the arm is hidden); the camera counts as moved once `trigger` of the
//! last `window` conclusive checks are flagged, and as steady again only after a whole window
//! without a flag (hysteresis).

use std::collections::VecDeque;

use super::drift::{DriftCheck, DriftParams};

#[derive(Clone, Debug)]
pub struct Monitor {
    window: usize,
    trigger: usize,
    threshold_mm: f64,
    /// The background check is noisier (far, flat surfaces): its own threshold.
    pub background_threshold_mm: f64,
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
            recent: VecDeque::new(),
            moved: false,
        }
    }

    /// One check; returns the flag it counted as, if any.
    pub fn update(
        &mut self,
        robot: Option<&DriftCheck>,
        background: Option<&DriftCheck>,
        p: &DriftParams,
    ) -> Verdict {
        let flag = match (robot, background) {
            (Some(r), _) if r.conclusive(p) => Some(r.displacement_mm > self.threshold_mm),
            (_, Some(b)) if b.conclusive(p) => {
                Some(b.displacement_mm > self.background_threshold_mm)
            }
            _ => None,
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
            ..Default::default()
        }
    }

    #[test]
    fn needs_several_flags_and_a_quiet_window_to_clear() {
        let p = DriftParams::default();
        let mut m = Monitor::new(5, 3, 2.0);
        m.update(Some(&c(5.0)), None, &p);
        m.update(Some(&c(0.1)), None, &p);
        m.update(Some(&c(5.0)), None, &p);
        assert!(!m.moved, "two flags of five are not a move");
        m.update(Some(&c(5.0)), None, &p);
        assert!(m.moved);
        for _ in 0..4 {
            m.update(Some(&c(0.1)), None, &p);
            assert!(m.moved, "hysteresis");
        }
        m.update(Some(&c(0.1)), None, &p);
        assert!(!m.moved);
        // A hidden robot defers to the background; nothing conclusive counts for nothing.
        let hidden = DriftCheck {
            matched: 3,
            ..Default::default()
        };
        assert_eq!(m.update(Some(&hidden), Some(&c(9.0)), &p), Verdict::Moved);
        assert_eq!(m.update(Some(&hidden), Some(&c(3.0)), &p), Verdict::Steady);
        assert_eq!(m.update(Some(&hidden), None, &p), Verdict::Inconclusive);
    }
}

//! Wall-clock time per stage of a job, for the result file and the benchmark.

use std::time::Instant;

pub struct Stages {
    start: Instant,
    last: Instant,
    pub laps: Vec<(String, f64)>,
}

impl Default for Stages {
    fn default() -> Self {
        Self::new()
    }
}

impl Stages {
    pub fn new() -> Self {
        let now = Instant::now();
        Self {
            start: now,
            last: now,
            laps: Vec::new(),
        }
    }

    /// Ends the stage `name`; returns its seconds.
    pub fn lap(&mut self, name: &str) -> f64 {
        let now = Instant::now();
        let dt = (now - self.last).as_secs_f64();
        self.laps.push((name.to_string(), dt));
        self.last = now;
        dt
    }

    pub fn total(&self) -> f64 {
        self.start.elapsed().as_secs_f64()
    }
}

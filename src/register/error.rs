//! Why a registration cannot be made.

#[derive(Debug, thiserror::Error)]
pub enum RegisterError {
    #[error("need at least 3 configurations, have {0}")]
    TooFewConfigurations(usize),
    #[error("configuration {0} has no observed points")]
    EmptyConfiguration(usize),
    #[error("the configuration centroids are collinear or coincident: move the robot to more varied poses")]
    Degenerate,
    #[error("only {0} correspondences within {1} m: the initial estimate is too far off or the mask is wrong")]
    TooFewMatches(usize, f64),
}

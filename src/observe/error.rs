//! What can be wrong with a depth or mask image.

#[derive(Debug, thiserror::Error)]
pub enum ObserveError {
    #[error("{origin}: {msg}")]
    Image { origin: String, msg: String },
}

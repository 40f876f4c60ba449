//! What can go wrong with SAM 2: the library, the model files, the inputs.

#[derive(Debug, Clone, thiserror::Error)]
#[error("SAM 2: {0}")]
pub struct Sam2Error(pub String);

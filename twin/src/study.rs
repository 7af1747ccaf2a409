//! Design studies (placeholder, being written).

//! Reduction of frame archives (paper Sec. 4): registration of the detector geometry and
//! frame jitter, and aperture photometry with reconstruction on detector frames. Every
//! function here is pure computation on in-memory frames; reading and writing belong to the
//! pipeline runner (issue 5, in progress).

pub mod jitter;
pub mod photometry;
pub mod register;
pub mod strehl;

#[cfg(test)]
mod tests;

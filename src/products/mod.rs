//! Products of the design commands: everything `cmws design build` writes, and response
//! curves. Each writes into a staged directory or atomically, never a partial product.

pub mod archive;
pub mod closed_loop;
pub mod contrast;
pub mod design_build;
pub mod paper;
pub mod pictures;
pub mod response_curve;

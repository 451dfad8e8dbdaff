//! Products of the design commands: everything `cmws design build` writes, and response
//! curves. Each writes into a staged directory or atomically, never a partial product.

pub mod design_build;
pub mod pictures;
pub mod response_curve;

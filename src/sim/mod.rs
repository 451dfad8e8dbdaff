//! Simulations built on the sensor model: the idealised closed loop of paper Sec. 3 and its
//! convergence map, and the copy-layout search of `cmws design optimise` judged by them.

pub mod closed_loop;
pub mod control;
pub mod convergence;
pub mod detector;
pub mod layout;
pub mod live;
pub mod observe;
pub mod scenario;
pub mod science_loop;

#[cfg(test)]
mod tests;

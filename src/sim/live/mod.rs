//! The live actors of a loop through ImageStreamIO streams: the bench player that posts a
//! scenario's frames at their rate ([`player`]), the lock-step producer of a loop closed
//! across processes ([`lock_step`]), and the deformable mirror that integrates the sensor's
//! coefficients ([`mirror`]) by the law the idealised loop uses
//! ([`crate::sim::closed_loop::integrate`]).

pub mod lock_step;
pub mod mirror;
pub mod player;

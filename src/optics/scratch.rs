//! Per-thread work buffers held across a parallel call: taken out of their thread-local
//! slot for the call and put back after, so that a task the waiting thread runs meanwhile
//! (rayon steals work while it waits) finds the slot free and makes its own buffers
//! instead of finding them borrowed.

use std::cell::RefCell;
use std::thread::LocalKey;

/// Runs `f` on this thread's buffers in `slot`, taken out for the call.
pub fn with_taken<T: Default, R>(
    slot: &'static LocalKey<RefCell<T>>,
    f: impl FnOnce(&mut T) -> R,
) -> R {
    let mut buffers = slot.with(RefCell::take);
    let result = f(&mut buffers);
    slot.with(|s| s.replace(buffers));
    result
}

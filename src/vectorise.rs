//! Runs a kernel compiled for AVX2 where the CPU has it, so plain loops written for the
//! compiler to vectorise get the wider registers. Without FMA: the same operations in the
//! same order, so the bits do not depend on the CPU.

/// Whether the wide kernels may run: always, but in a test that asks for the portable
/// paths ([`tests::portable`]) to check that they give the same bits.
#[inline(always)]
pub(crate) fn wide_allowed() -> bool {
    #[cfg(test)]
    if tests::PORTABLE.load(std::sync::atomic::Ordering::Relaxed) {
        return false;
    }
    true
}

/// Runs `f` compiled for AVX2 where the CPU has it: `f`, inlined into the AVX2 function, is
/// vectorised with its wider registers. Mark the closure `#[inline(always)]`: a closure left
/// out of line is compiled for the baseline CPU.
#[inline(always)]
pub(crate) fn vectorised<R>(f: impl FnOnce() -> R) -> R {
    #[cfg(target_arch = "x86_64")]
    if wide_allowed() && std::arch::is_x86_feature_detected!("avx2") {
        #[target_feature(enable = "avx2")]
        unsafe fn avx2<R>(f: impl FnOnce() -> R) -> R {
            f()
        }
        // SAFETY: the CPU has AVX2
        return unsafe { avx2(f) };
    }
    f()
}

/// [`vectorised`] for kernels written with `mul_add`, compiled for AVX2 and FMA where the CPU
/// has both. A fused multiply-add rounds once on every CPU (in software where the hardware
/// lacks it), so here too the bits do not depend on the CPU, only the speed.
#[inline(always)]
pub(crate) fn fused<R>(f: impl FnOnce() -> R) -> R {
    #[cfg(target_arch = "x86_64")]
    if wide_allowed()
        && std::arch::is_x86_feature_detected!("avx2")
        && std::arch::is_x86_feature_detected!("fma")
    {
        #[target_feature(enable = "avx2,fma")]
        unsafe fn avx2_fma<R>(f: impl FnOnce() -> R) -> R {
            f()
        }
        // SAFETY: the CPU has AVX2 and FMA
        return unsafe { avx2_fma(f) };
    }
    f()
}

#[cfg(test)]
pub(crate) mod tests {
    use std::sync::atomic::{AtomicBool, Ordering};
    use std::sync::Mutex;

    /// Set while a test runs everything on the portable paths.
    pub(crate) static PORTABLE: AtomicBool = AtomicBool::new(false);
    /// Held by such a test and by the one that checks it, so that one at a time flips it.
    static ONE: Mutex<()> = Mutex::new(());

    /// `f` with every wide kernel on its portable path (other tests running meanwhile take
    /// it too: the same bits, as the test of this claim checks, only slower).
    pub(crate) fn portable<R>(f: impl FnOnce() -> R) -> R {
        let _one = ONE.lock().unwrap_or_else(|p| p.into_inner());
        PORTABLE.store(true, Ordering::Relaxed);
        let r = f();
        PORTABLE.store(false, Ordering::Relaxed);
        r
    }
}

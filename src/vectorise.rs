//! Runs a kernel compiled for AVX2 where the CPU has it, so plain loops written for the
//! compiler to vectorise get the wider registers. Without FMA: the same operations in the
//! same order, so the bits do not depend on the CPU.

/// Runs `f` compiled for AVX2 where the CPU has it: `f`, inlined into the AVX2 function, is
/// vectorised with its wider registers. Mark the closure `#[inline(always)]`: a closure left
/// out of line is compiled for the baseline CPU.
#[inline(always)]
pub(crate) fn vectorised<R>(f: impl FnOnce() -> R) -> R {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") {
        #[target_feature(enable = "avx2")]
        unsafe fn avx2<R>(f: impl FnOnce() -> R) -> R {
            f()
        }
        // SAFETY: the CPU has AVX2
        return unsafe { avx2(f) };
    }
    f()
}

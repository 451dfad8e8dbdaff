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

/// [`vectorised`] for kernels written with `mul_add`, compiled for AVX2 and FMA where the CPU
/// has both. A fused multiply-add rounds once on every CPU (in software where the hardware
/// lacks it), so here too the bits do not depend on the CPU, only the speed.
#[inline(always)]
pub(crate) fn fused<R>(f: impl FnOnce() -> R) -> R {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma") {
        #[target_feature(enable = "avx2,fma")]
        unsafe fn avx2_fma<R>(f: impl FnOnce() -> R) -> R {
            f()
        }
        // SAFETY: the CPU has AVX2 and FMA
        return unsafe { avx2_fma(f) };
    }
    f()
}

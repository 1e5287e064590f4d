//! Vector instructions beyond the target's baseline, detected at run time: the compositor's
//! band loop and the warp's row loop are compiled twice, for the baseline (SSE2 on x86-64) and
//! for AVX2, and each frame takes the one the CPU runs. The two give the same bits: the same
//! operations in the same order, only encoded differently (no fused multiply-add).

/// Whether the CPU has AVX2, BMI1 and BMI2 (detected once, then a load of a cached flag).
#[inline]
pub(crate) fn avx2() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::arch::is_x86_feature_detected!("avx2")
            && std::arch::is_x86_feature_detected!("bmi1")
            && std::arch::is_x86_feature_detected!("bmi2")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

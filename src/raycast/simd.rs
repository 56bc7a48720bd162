//! Which instruction set the kernels run with: the widest this CPU has
//! (AVX-512, AVX2+FMA, or the portable code), capped by the caller's
//! choice. The kernels differ by rounding only (AVX-512 and AVX2 not even
//! that: the same operations per lane).

use super::RenderOptions;

/// The instruction sets a render's sampling kernel may use.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum SimdChoice {
    /// The widest kernel this CPU has (AVX-512, else AVX2+FMA, else portable).
    #[default]
    Auto,
    /// At most AVX2+FMA (same bits as AVX-512: the same operations per lane).
    Avx2,
    /// The portable kernel (no fused multiply-adds).
    Portable,
}

#[derive(Clone, Copy, PartialEq, Eq, Debug)]
pub(super) enum Simd {
    Baseline,
    #[cfg(target_arch = "x86_64")]
    Avx2Fma,
    /// The render kernel only ([`render_simd`]).
    #[cfg(target_arch = "x86_64")]
    Avx512,
}

/// The name of the sampling kernel [`render`] runs with `opt` on this CPU:
/// `"avx512"`, `"avx2+fma"` or `"portable"`.
pub fn kernel_name(opt: &RenderOptions) -> &'static str {
    match render_simd(opt.simd) {
        Simd::Baseline => "portable",
        #[cfg(target_arch = "x86_64")]
        Simd::Avx512 => "avx512",
        #[cfg(target_arch = "x86_64")]
        Simd::Avx2Fma => "avx2+fma",
    }
}

/// The render kernel for `choice` on this CPU: AVX-512 where the CPU has it
/// (and neither `choice` nor `BRICKCAST_SIMD=avx2|baseline` caps it).
pub(super) fn render_simd(choice: SimdChoice) -> Simd {
    match (choice, simd_level()) {
        (SimdChoice::Portable, _) | (_, Simd::Baseline) => Simd::Baseline,
        #[cfg(target_arch = "x86_64")]
        (SimdChoice::Auto, Simd::Avx2Fma)
            if std::env::var("BRICKCAST_SIMD").map(|v| v != "avx2").unwrap_or(true)
                && is_x86_feature_detected!("avx512f") =>
        {
            Simd::Avx512
        }
        (_, level) => level,
    }
}

/// Checks `BRICKCAST_SIMD` (unset, empty or `auto`: the widest kernels this
/// CPU has; `avx2`: no AVX-512; `baseline`: the portable kernels), so a
/// misspelt value is refused rather than silently taken as `auto`.
pub fn check_simd_env() -> anyhow::Result<()> {
    match std::env::var("BRICKCAST_SIMD") {
        Err(std::env::VarError::NotPresent) => Ok(()),
        Ok(v) if matches!(v.as_str(), "" | "auto" | "avx2" | "baseline") => Ok(()),
        Ok(v) => anyhow::bail!("BRICKCAST_SIMD '{v}': expected auto, avx2 or baseline (or unset)"),
        Err(std::env::VarError::NotUnicode(v)) => {
            anyhow::bail!("BRICKCAST_SIMD {v:?}: expected auto, avx2 or baseline (or unset)")
        }
    }
}

/// The widest instruction set this CPU has that the kernel is compiled for
/// (checked at run time; `BRICKCAST_SIMD=baseline` forces the portable path).
pub(super) fn simd_level() -> Simd {
    if std::env::var("BRICKCAST_SIMD").map(|v| v == "baseline").unwrap_or(false) {
        return Simd::Baseline;
    }
    #[cfg(target_arch = "x86_64")]
    if is_x86_feature_detected!("avx2") && is_x86_feature_detected!("fma") {
        return Simd::Avx2Fma;
    }
    Simd::Baseline
}

/// The instructions the exact projection is compiled for on this CPU
/// (`BRICKCAST_SIMD=avx2` leaves AVX-512 out, `baseline` both).
#[derive(Clone, Copy, PartialEq, Eq, Debug)]
pub(super) enum ProjSimd {
    Baseline,
    #[cfg(target_arch = "x86_64")]
    Avx2,
    #[cfg(target_arch = "x86_64")]
    Avx512,
}

/// The instructions the exact projection runs with here: "avx512" (the
/// slab walk and the packets), "avx2" or "baseline" (both of those fall
/// back to the cell walk), so tests can say what they compared.
#[doc(hidden)]
pub fn projection_kernel_name() -> &'static str {
    match proj_simd() {
        ProjSimd::Baseline => "baseline",
        #[cfg(target_arch = "x86_64")]
        ProjSimd::Avx2 => "avx2",
        #[cfg(target_arch = "x86_64")]
        ProjSimd::Avx512 => "avx512",
    }
}

pub(super) fn proj_simd() -> ProjSimd {
    match simd_level() {
        Simd::Baseline => ProjSimd::Baseline,
        #[cfg(target_arch = "x86_64")]
        Simd::Avx2Fma => {
            let avx2_only = std::env::var("BRICKCAST_SIMD").map(|v| v == "avx2").unwrap_or(false);
            if !avx2_only && is_x86_feature_detected!("avx512f") && is_x86_feature_detected!("avx512dq") {
                ProjSimd::Avx512
            } else {
                ProjSimd::Avx2
            }
        }
        // (`simd_level` never says AVX-512; `render_simd` does.)
        #[cfg(target_arch = "x86_64")]
        Simd::Avx512 => ProjSimd::Avx512,
    }
}

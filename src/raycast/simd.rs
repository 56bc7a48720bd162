//! Which instruction sets the kernels run with, chosen once: a caller's
//! [`SimdChoice`] (the library's default is [`SimdChoice::Auto`]; a program
//! may read `BRICKCAST_SIMD` with [`SimdChoice::from_env`], as the CLI does)
//! is resolved on this CPU by [`SimdChoice::resolve`], the one place the
//! CPU's features are checked, and the resolved [`Simd`] is carried in the
//! options ([`super::RenderOptions::simd`], [`super::ProjectOptions::simd`]).
//! The library never reads the environment. The kernels differ by rounding
//! only (AVX-512 and AVX2 not even that: the same operations per lane).

use super::RenderOptions;

/// The instruction sets the kernels may use, from the narrowest: ordered,
/// so `a.min(b)` is the narrower of two choices.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Default)]
pub enum SimdChoice {
    /// The portable kernels (no fused multiply-adds).
    Portable,
    /// At most AVX2+FMA (same bits as AVX-512: the same operations per lane).
    Avx2,
    /// The widest kernels this CPU has (AVX-512, else AVX2+FMA, else portable).
    #[default]
    Auto,
}

impl SimdChoice {
    /// What `BRICKCAST_SIMD` asks for (unset, empty or `auto`: the widest
    /// kernels this CPU has; `avx2`: no AVX-512; `baseline`: the portable
    /// kernels), so a misspelt value is refused rather than silently taken
    /// as `auto`. For a program to call once (the CLI does): the library
    /// itself never reads the environment.
    pub fn from_env() -> anyhow::Result<SimdChoice> {
        match std::env::var("BRICKCAST_SIMD") {
            Err(std::env::VarError::NotPresent) => Ok(SimdChoice::Auto),
            Ok(v) => match v.as_str() {
                "" | "auto" => Ok(SimdChoice::Auto),
                "avx2" => Ok(SimdChoice::Avx2),
                "baseline" => Ok(SimdChoice::Portable),
                _ => anyhow::bail!("BRICKCAST_SIMD '{v}': expected auto, avx2 or baseline (or unset)"),
            },
            Err(std::env::VarError::NotUnicode(v)) => {
                anyhow::bail!("BRICKCAST_SIMD {v:?}: expected auto, avx2 or baseline (or unset)")
            }
        }
    }

    /// The kernels this choice runs on this CPU (checked here, at run time;
    /// the result goes in the options, so no render or projection checks
    /// again): the render kernel AVX-512 where the CPU has AVX-512F, the
    /// exact projection's where it also has AVX-512DQ (both only for
    /// [`SimdChoice::Auto`]), else AVX2 where the CPU has AVX2 and FMA
    /// (not for [`SimdChoice::Portable`]), else the portable ones.
    pub fn resolve(self) -> Simd {
        #[cfg(target_arch = "x86_64")]
        if self != SimdChoice::Portable && is_x86_feature_detected!("avx2") && is_x86_feature_detected!("fma") {
            let wide = self == SimdChoice::Auto && is_x86_feature_detected!("avx512f");
            return Simd {
                render: if wide { RenderSimd::Avx512 } else { RenderSimd::Avx2Fma },
                project: if wide && is_x86_feature_detected!("avx512dq") { ProjSimd::Avx512 } else { ProjSimd::Avx2 },
            };
        }
        Simd::PORTABLE
    }
}

/// The kernels a render or a projection runs with: a [`SimdChoice`]
/// resolved on this CPU ([`SimdChoice::resolve`]). Made only there (or
/// [`Simd::PORTABLE`]), so a kernel it names is one this CPU has.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Simd {
    pub(super) render: RenderSimd,
    pub(super) project: ProjSimd,
}

impl Simd {
    /// The portable kernels, on any CPU.
    pub const PORTABLE: Simd = Simd { render: RenderSimd::Baseline, project: ProjSimd::Baseline };

    /// The widest kernels this CPU has ([`SimdChoice::Auto`] resolved).
    pub fn detect() -> Simd {
        SimdChoice::Auto.resolve()
    }

    /// The name of the volume render's sampling kernel: `"avx512"`,
    /// `"avx2+fma"` or `"portable"`.
    pub fn kernel_name(self) -> &'static str {
        match self.render {
            RenderSimd::Baseline => "portable",
            #[cfg(target_arch = "x86_64")]
            RenderSimd::Avx512 => "avx512",
            #[cfg(target_arch = "x86_64")]
            RenderSimd::Avx2Fma => "avx2+fma",
        }
    }

    /// The instructions of the exact projection: "avx512" (the slab walk
    /// and the packets), "avx2" or "baseline" (both of those fall back to
    /// the cell walk), so tests can say what they compared.
    pub fn projection_kernel_name(self) -> &'static str {
        match self.project {
            ProjSimd::Baseline => "baseline",
            #[cfg(target_arch = "x86_64")]
            ProjSimd::Avx2 => "avx2",
            #[cfg(target_arch = "x86_64")]
            ProjSimd::Avx512 => "avx512",
        }
    }
}

/// The library's default: [`Simd::detect`].
impl Default for Simd {
    fn default() -> Self {
        Simd::detect()
    }
}

/// The volume render's kernel.
#[derive(Clone, Copy, PartialEq, Eq, Debug)]
pub(super) enum RenderSimd {
    Baseline,
    #[cfg(target_arch = "x86_64")]
    Avx2Fma,
    #[cfg(target_arch = "x86_64")]
    Avx512,
}

/// The instructions the exact projection is compiled for.
#[derive(Clone, Copy, PartialEq, Eq, Debug)]
pub(super) enum ProjSimd {
    Baseline,
    #[cfg(target_arch = "x86_64")]
    Avx2,
    #[cfg(target_arch = "x86_64")]
    Avx512,
}

/// The name of the sampling kernel [`super::render`] runs with `opt`:
/// `"avx512"`, `"avx2+fma"` or `"portable"` ([`Simd::kernel_name`]).
pub fn kernel_name(opt: &RenderOptions) -> &'static str {
    opt.simd.kernel_name()
}

/// The instructions the exact projection runs with `simd`
/// ([`Simd::projection_kernel_name`]).
#[doc(hidden)]
pub fn projection_kernel_name(simd: Simd) -> &'static str {
    simd.projection_kernel_name()
}

/// Checks `BRICKCAST_SIMD` as [`SimdChoice::from_env`] reads it (the same
/// messages), for a program that only validates it.
pub fn check_simd_env() -> anyhow::Result<()> {
    SimdChoice::from_env().map(|_| ())
}

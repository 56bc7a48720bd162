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
    /// At most AVX-512 (the render's AVX-512F kernel, the projection's
    /// AVX-512DQ one).
    Avx512,
    /// The widest kernels this CPU has (AVX-512, else AVX2+FMA, else portable).
    #[default]
    Auto,
}

/// What `BRICKCAST_SIMD` may say.
const SIMD_VALUES: &str = "auto, portable, avx2, avx512 or neon (or unset)";

impl SimdChoice {
    /// What `BRICKCAST_SIMD` asks for: unset, empty or `auto`, the widest
    /// kernels this CPU has; `portable` (or `baseline`), the portable
    /// kernels; `avx2`, the AVX2+FMA kernels; `avx512`, the AVX-512 ones.
    /// A misspelt value is refused rather than silently taken as `auto`,
    /// and so is a path this CPU lacks ([`SimdChoice::available`]), or
    /// `neon` (no NEON kernels exist yet). For a program to call once (the
    /// CLI does): the library itself never reads the environment.
    pub fn from_env() -> anyhow::Result<SimdChoice> {
        let choice = match std::env::var("BRICKCAST_SIMD") {
            Err(std::env::VarError::NotPresent) => SimdChoice::Auto,
            Ok(v) => match v.as_str() {
                "" | "auto" => SimdChoice::Auto,
                "portable" | "baseline" => SimdChoice::Portable,
                "avx2" => SimdChoice::Avx2,
                "avx512" => SimdChoice::Avx512,
                "neon" => anyhow::bail!(
                    "BRICKCAST_SIMD 'neon': brickcast has no NEON kernels yet (on aarch64 the portable ones run); use auto or portable"
                ),
                _ => anyhow::bail!("BRICKCAST_SIMD '{v}': expected {SIMD_VALUES}"),
            },
            Err(std::env::VarError::NotUnicode(v)) => anyhow::bail!("BRICKCAST_SIMD {v:?}: expected {SIMD_VALUES}"),
        };
        choice.available()?;
        Ok(choice)
    }

    /// Refuses a path this CPU cannot run, naming what it lacks:
    /// `Avx2` without AVX2 and FMA, `Avx512` without AVX-512F and
    /// AVX-512DQ (or AVX2 and FMA, which its kernels also use).
    pub fn available(self) -> anyhow::Result<()> {
        let lacks: Vec<&str> = match self {
            SimdChoice::Portable | SimdChoice::Auto => Vec::new(),
            SimdChoice::Avx2 => missing(&["avx2", "fma"]),
            SimdChoice::Avx512 => missing(&["avx2", "fma", "avx512f", "avx512dq"]),
        };
        if lacks.is_empty() {
            return Ok(());
        }
        let name = if self == SimdChoice::Avx2 { "avx2" } else { "avx512" };
        anyhow::bail!("BRICKCAST_SIMD '{name}': this CPU lacks {} (use auto, or portable)", lacks.join(", "))
    }

    /// The kernels this choice runs on this CPU (checked here, at run time;
    /// the result goes in the options, so no render or projection checks
    /// again): the render kernel AVX-512 where the CPU has AVX-512F, the
    /// exact projection's where it also has AVX-512DQ (both only for
    /// [`SimdChoice::Auto`] and [`SimdChoice::Avx512`]), else AVX2 where the CPU has AVX2 and FMA
    /// (not for [`SimdChoice::Portable`]), else the portable ones.
    pub fn resolve(self) -> Simd {
        #[cfg(target_arch = "x86_64")]
        if self != SimdChoice::Portable && is_x86_feature_detected!("avx2") && is_x86_feature_detected!("fma") {
            let wide = self >= SimdChoice::Avx512 && is_x86_feature_detected!("avx512f");
            return Simd {
                render: if wide { RenderSimd::Avx512 } else { RenderSimd::Avx2Fma },
                project: if wide && is_x86_feature_detected!("avx512dq") { ProjSimd::Avx512 } else { ProjSimd::Avx2 },
            };
        }
        Simd::PORTABLE
    }
}

/// The features of `names` this CPU lacks (every one off x86-64).
fn missing(names: &[&'static str]) -> Vec<&'static str> {
    names
        .iter()
        .copied()
        .filter(|n| {
            #[cfg(target_arch = "x86_64")]
            {
                !match *n {
                    "avx2" => is_x86_feature_detected!("avx2"),
                    "fma" => is_x86_feature_detected!("fma"),
                    "avx512f" => is_x86_feature_detected!("avx512f"),
                    "avx512dq" => is_x86_feature_detected!("avx512dq"),
                    _ => false,
                }
            }
            #[cfg(not(target_arch = "x86_64"))]
            {
                let _ = n;
                true
            }
        })
        .collect()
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

//! Runtime instruction-set dispatch for the CPU hot loops. The crate is built for the target's
//! baseline (SSE2 on x86-64); [`with_wide_simd`] runs a closure inside a function compiled for
//! AVX-512 (F, VL, BW, DQ) or else AVX2 + FMA when the CPU has them, so that the code inlined
//! into it (the corrector's point loop and its nearest-neighbour scans, marked
//! `#[inline(always)]`) uses the wider registers and instruction set (AVX-512 also doubles the
//! vector registers and adds mask registers: S1 ran 16% faster with it than with AVX2 on an AMD
//! EPYC with AVX-512). The closure itself must be `#[inline(always)]` too: a plain
//! closure is compiled as a function of its own at the baseline, and the AVX2 copy only jumps
//! to it (which the descent did until the closures were marked). Rust never contracts `a * b + c` into an FMA and never
//! reassociates, so both paths compute the same operations in the same order and return the
//! same bits (tested in `tests/corrector_accuracy.rs`).
//!
//! This, `nn::block16` and `nn::block8` (the sixteen- and eight-query scans),
//! `corrector::point_block16` and `corrector::point_block8` (the SIMD point loops) are the
//! crate's only modules with `unsafe`. Here: calling a `#[target_feature]` function is
//! unsafe because it is undefined on a CPU without those features, which is what the runtime
//! check rules out.
#![allow(unsafe_code)]

/// Which instruction set [`with_wide_simd`] runs its closure with on this CPU.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Isa {
    /// The build's baseline (SSE2 on x86-64).
    Baseline,
    /// AVX2 + FMA, detected at run time.
    Avx2Fma,
    /// AVX-512 (F, VL, BW, DQ) with AVX2 + FMA, detected at run time.
    Avx512,
}

impl Isa {
    pub fn name(self) -> &'static str {
        match self {
            Isa::Baseline => "baseline",
            Isa::Avx2Fma => "AVX2+FMA",
            Isa::Avx512 => "AVX-512",
        }
    }
}

/// The widest instruction set of [`Isa`] this CPU runs, unless `CERTIPOSE_SIMD=baseline` asks
/// for the baseline or `CERTIPOSE_SIMD=avx2` for at most AVX2 + FMA (to compare the paths on
/// one machine).
pub fn detected() -> Isa {
    static DETECTED: std::sync::OnceLock<Isa> = std::sync::OnceLock::new();
    *DETECTED.get_or_init(|| {
        if std::env::var("CERTIPOSE_SIMD").is_ok_and(|v| v == "baseline") {
            return Isa::Baseline;
        }
        #[cfg(target_arch = "x86_64")]
        if !std::env::var("CERTIPOSE_SIMD").is_ok_and(|v| v == "avx2") && has_avx512() {
            return Isa::Avx512;
        }
        #[cfg(target_arch = "x86_64")]
        if std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma") {
            return Isa::Avx2Fma;
        }
        Isa::Baseline
    })
}

/// Runs `f` compiled for [`detected`]'s instruction set.
#[inline(always)]
pub fn with_wide_simd<R>(f: impl FnOnce() -> R) -> R {
    with_isa(detected(), f)
}

/// Runs `f` compiled for `isa`, falling back to the baseline where this CPU lacks `isa`.
#[inline(always)]
pub fn with_isa<R>(isa: Isa, f: impl FnOnce() -> R) -> R {
    #[cfg(target_arch = "x86_64")]
    if isa == Isa::Avx512 && has_avx512() {
        // SAFETY: `avx512` is compiled for these features, and this CPU executes them all
        // (checked just above).
        return unsafe { avx512(f) };
    }
    #[cfg(target_arch = "x86_64")]
    if isa == Isa::Avx2Fma
        && std::is_x86_feature_detected!("avx2")
        && std::is_x86_feature_detected!("fma")
    {
        // SAFETY: `avx2_fma` is compiled for AVX2 and FMA, and this CPU executes both (checked
        // just above).
        return unsafe { avx2_fma(f) };
    }
    let _ = isa;
    f()
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn avx2_fma<R>(f: impl FnOnce() -> R) -> R {
    f()
}

/// Whether this CPU runs [`Isa::Avx512`]'s features (AVX-512 F, VL, BW, DQ, AVX2, FMA).
#[cfg(target_arch = "x86_64")]
pub(crate) fn has_avx512() -> bool {
    std::is_x86_feature_detected!("avx512f")
        && std::is_x86_feature_detected!("avx512vl")
        && std::is_x86_feature_detected!("avx512bw")
        && std::is_x86_feature_detected!("avx512dq")
        && std::is_x86_feature_detected!("avx2")
        && std::is_x86_feature_detected!("fma")
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512vl,avx512bw,avx512dq,avx2,fma")]
unsafe fn avx512<R>(f: impl FnOnce() -> R) -> R {
    f()
}

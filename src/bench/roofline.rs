//! The roofline of `certipose bench` (docs/PERFORMANCE.md): what this machine allows for the
//! kinds of work the CPU corrector and the certificates do, and how close they come.
//!
//! The corrector's inner loop is a nearest-neighbour search over a candidate grid: per query a
//! cell lookup, then per candidate one index load, one gather of a 12-byte sample (from an
//! array that fits in L1/L2: 1000 samples are 12 KB) and one squared distance. That is bound
//! by loads and gathers as much as by flops, so the model has two ceilings, both measured here
//! on every core with microbenchmarks compiled like the rest of this build:
//! - **gathers**: independent random 12-byte loads from a 12 KB array, with their indices
//!   read from a second array (the candidate lists' pattern), per second;
//! - **flops**: independent `a·x + b` chains over `[f32; 16]` accumulators (vectorised to what
//!   this build targets), per second.
//!
//! The work is counted explicitly from the run's own counters (distance evaluations, queries)
//! with fixed costs per item ([`EVAL_FLOPS`], [`QUERY_FLOPS`], [`EVAL_GATHERS`],
//! [`QUERY_GATHERS`]). A row's time bound is the larger of flops / flop ceiling and gathers /
//! gather ceiling; its fraction of the roofline is that bound over the time measured. Peak
//! numbers from the CPU's datasheet side (widest SIMD, FMA) are printed beside the measured
//! ceilings, with the clock read from `/proc/cpuinfo` (the current clock, not the boost).

use std::hint::black_box;
use std::time::Instant;

use serde::Serialize;

/// Flops of one distance evaluation: 3 subtractions, 3 multiplications, 2 additions.
pub const EVAL_FLOPS: f64 = 8.0;
/// Loads of one distance evaluation: the candidate's index and the sample (one gather).
pub const EVAL_GATHERS: f64 = 2.0;
/// Flops of one query besides its evaluations: the point transformed by the pose (9
/// multiplications, 9 additions), its cell (3 subtractions, 3 multiplications, 3 floors,
/// index arithmetic ~4), the truncated residual and its gradient contribution (~12).
pub const QUERY_FLOPS: f64 = 43.0;
/// Loads of one query besides its evaluations: the point and the cell's two offsets.
pub const QUERY_GATHERS: f64 = 3.0;

/// What the machine allows, measured and stated.
#[derive(Clone, Debug, Serialize)]
pub struct Machine {
    /// Threads the corrector runs on (rayon's pool).
    pub threads: usize,
    /// f32 lanes of the widest SIMD the CPU offers (AVX-512: 16, AVX2: 8, SSE/NEON: 4).
    pub cpu_simd_lanes: usize,
    pub cpu_fma: bool,
    /// f32 lanes this build is compiled for (its target features; the default x86-64 target
    /// is SSE2: 4).
    pub build_simd_lanes: usize,
    pub build_fma: bool,
    /// Clock in GHz and where it was read (`None` where it cannot be read).
    pub clock_ghz: Option<f64>,
    pub clock_source: String,
    /// threads × CPU lanes × 2 (FMA) × 2 (FMA ports, as on current x86 and Arm cores) × clock:
    /// what code built for this CPU's widest SIMD could reach. This build's own ceiling is the
    /// measured one (how many ports take its separate multiplies and adds varies by core).
    pub cpu_peak_gflops: Option<f64>,
    /// The measured ceilings.
    pub measured_gflops: f64,
    pub measured_ggathers: f64,
}

/// A row's work per second and its fraction of the roofline.
#[derive(Clone, Copy, Debug, Serialize)]
pub struct Roofline {
    pub queries_per_s: f64,
    pub evals_per_s: f64,
    pub gflops: f64,
    pub ggathers: f64,
    /// `flops` or `gathers`: the ceiling that bounds this work.
    pub bound: &'static str,
    /// Bound time over measured time (1 = at the roofline).
    pub fraction: f64,
    /// The measured ceilings it is held against.
    pub ceiling_gflops: f64,
    pub ceiling_ggathers: f64,
}

impl Machine {
    /// Detects the CPU and measures the two ceilings (best of five runs each, about half a
    /// second in all).
    pub fn measure() -> Machine {
        let threads = rayon::current_num_threads();
        let (cpu_simd_lanes, cpu_fma) = cpu_simd();
        let (build_simd_lanes, build_fma) = build_simd();
        let (clock_ghz, clock_source) = clock();
        let fma_flops = if cpu_fma { 4.0 } else { 2.0 };
        let cpu_peak_gflops =
            clock_ghz.map(|c| threads as f64 * cpu_simd_lanes as f64 * fma_flops * c);
        Machine {
            threads,
            cpu_simd_lanes,
            cpu_fma,
            build_simd_lanes,
            build_fma,
            clock_ghz,
            clock_source,
            cpu_peak_gflops,
            measured_gflops: best_of(5, || measure_flops(threads)) / 1e9,
            measured_ggathers: best_of(5, || measure_gathers(threads)) / 1e9,
        }
    }

    /// The roofline of work of `evals` distance evaluations and `queries` queries per instance
    /// at `instances_per_s`.
    pub fn roofline(&self, instances_per_s: f64, evals: f64, queries: f64) -> Roofline {
        let flops = evals * EVAL_FLOPS + queries * QUERY_FLOPS;
        let gathers = evals * EVAL_GATHERS + queries * QUERY_GATHERS;
        let t_flops = flops / (self.measured_gflops * 1e9);
        let t_gathers = gathers / (self.measured_ggathers * 1e9);
        let measured = 1.0 / instances_per_s;
        Roofline {
            queries_per_s: queries * instances_per_s,
            evals_per_s: evals * instances_per_s,
            gflops: flops * instances_per_s / 1e9,
            ggathers: gathers * instances_per_s / 1e9,
            bound: if t_flops >= t_gathers {
                "flops"
            } else {
                "gathers"
            },
            fraction: t_flops.max(t_gathers) / measured,
            ceiling_gflops: self.measured_gflops,
            ceiling_ggathers: self.measured_ggathers,
        }
    }

    /// One paragraph for the bench's output.
    pub fn describe(&self) -> String {
        let f = |x: Option<f64>| x.map_or("?".into(), |x| format!("{x:.0}"));
        format!(
            "machine: {} threads; CPU SIMD {} f32 lanes{}, this build {} lanes{} (the corrector \
             dispatches at run time to {}); clock {} GHz ({}); CPU peak {} GFLOP/s; measured ceilings of this build {:.1} GFLOP/s and {:.2} G \
             gathers/s (all threads)",
            self.threads,
            self.cpu_simd_lanes,
            if self.cpu_fma { " + FMA" } else { "" },
            self.build_simd_lanes,
            if self.build_fma { " + FMA" } else { "" },
            crate::math::isa::detected().name(),
            self.clock_ghz.map_or("?".into(), |c| format!("{c:.2}")),
            self.clock_source,
            f(self.cpu_peak_gflops),
            self.measured_gflops,
            self.measured_ggathers,
        )
    }
}

/// `f(t)` on `threads` threads of their own at once (a thread pool may run two items on one
/// thread while the other is still waking up, halving the measure).
fn on_threads(threads: usize, f: impl Fn(usize) -> f32 + Sync) -> Vec<f32> {
    std::thread::scope(|scope| {
        let handles: Vec<_> = (0..threads)
            .map(|t| {
                let f = &f;
                scope.spawn(move || f(t))
            })
            .collect();
        handles
            .into_iter()
            .map(|h| h.join().expect("measurement thread"))
            .collect()
    })
}

/// The highest of `n` measurements: a ceiling is what the machine can do, and a slower run is
/// one that was interrupted (a VM's stolen time, a clock ramping up).
fn best_of(n: usize, f: impl Fn() -> f64) -> f64 {
    (0..n).map(|_| f()).fold(0.0, f64::max)
}

#[allow(unreachable_code)]
fn cpu_simd() -> (usize, bool) {
    #[cfg(target_arch = "x86_64")]
    {
        let fma = std::arch::is_x86_feature_detected!("fma");
        let lanes = if std::arch::is_x86_feature_detected!("avx512f") {
            16
        } else if std::arch::is_x86_feature_detected!("avx2") {
            8
        } else {
            4
        };
        return (lanes, fma);
    }
    #[cfg(target_arch = "aarch64")]
    {
        return (4, true);
    }
    (1, false)
}

fn build_simd() -> (usize, bool) {
    let lanes = if cfg!(target_feature = "avx512f") {
        16
    } else if cfg!(target_feature = "avx2") {
        8
    } else if cfg!(any(target_feature = "sse2", target_feature = "neon")) {
        4
    } else {
        1
    };
    (
        lanes,
        cfg!(target_feature = "fma") || cfg!(target_arch = "aarch64"),
    )
}

/// The clock from `/proc/cpuinfo`'s first `cpu MHz` (Linux).
fn clock() -> (Option<f64>, String) {
    let mhz = std::fs::read_to_string("/proc/cpuinfo").ok().and_then(|t| {
        t.lines()
            .find(|l| l.starts_with("cpu MHz"))
            .and_then(|l| l.split(':').nth(1))
            .and_then(|v| v.trim().parse::<f64>().ok())
    });
    match mhz {
        Some(m) => (Some(m / 1e3), "/proc/cpuinfo cpu MHz, current clock".into()),
        None => (None, "not readable here".into()),
    }
}

/// Flops per second of independent `a·x + b` chains on `threads` threads.
fn measure_flops(threads: usize) -> f64 {
    const ROUNDS: usize = 2_000_000;
    let start = Instant::now();
    let sums = on_threads(threads, |t| {
        let mut acc = [[0.5f32 + t as f32; 16]; 8];
        let (a, b) = (black_box(0.999_9f32), black_box(1e-4f32));
        for _ in 0..ROUNDS {
            for chain in acc.iter_mut() {
                for x in chain.iter_mut() {
                    *x = *x * a + b;
                }
            }
        }
        acc.iter().flatten().sum()
    });
    black_box(sums);
    (threads * ROUNDS * 8 * 16 * 2) as f64 / start.elapsed().as_secs_f64()
}

/// Independent random 12-byte gathers per second (indices from a second array, samples in a
/// 12 KB array) on `threads` threads.
fn measure_gathers(threads: usize) -> f64 {
    const SAMPLES: usize = 1000;
    const INDICES: usize = 4096;
    const ROUNDS: usize = 2_000;
    let samples: Vec<[f32; 3]> = (0..SAMPLES)
        .map(|i| [i as f32, (i * 7) as f32, (i * 13) as f32])
        .collect();
    let mut state = 0x9e37_79b9_7f4a_7c15u64;
    let indices: Vec<u32> = (0..INDICES)
        .map(|_| {
            state = state
                .wrapping_mul(6_364_136_223_846_793_005)
                .wrapping_add(1_442_695_040_888_963_407);
            ((state >> 33) % SAMPLES as u64) as u32
        })
        .collect();
    let start = Instant::now();
    let sums = on_threads(threads, |_| {
        let (s, idx) = (black_box(&samples), black_box(&indices));
        // Eight independent accumulators: the loads, not the adds' latency, set the pace.
        let mut acc = [0f32; 8];
        for _ in 0..ROUNDS {
            for js in idx.chunks_exact(8) {
                for (a, &j) in acc.iter_mut().zip(js) {
                    let p = s[j as usize];
                    *a += p[0] + p[1] + p[2];
                }
            }
        }
        acc.iter().sum::<f32>()
    });
    black_box(sums);
    (threads * ROUNDS * INDICES) as f64 / start.elapsed().as_secs_f64()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_bound_is_the_slower_ceiling_and_the_fraction_its_share() {
        let m = Machine {
            threads: 1,
            cpu_simd_lanes: 8,
            cpu_fma: true,
            build_simd_lanes: 4,
            build_fma: false,
            clock_ghz: Some(2.0),
            clock_source: String::new(),
            cpu_peak_gflops: None,
            measured_gflops: 10.0,
            measured_ggathers: 1.0,
        };
        // 1e6 evaluations, no queries: 8e6 flops (0.8 ms) and 2e6 gathers (2 ms) per instance.
        let r = m.roofline(250.0, 1e6, 0.0);
        assert_eq!(r.bound, "gathers");
        assert!((r.fraction - 0.5).abs() < 1e-12, "{}", r.fraction);
        assert!((r.evals_per_s - 2.5e8).abs() < 1.0);
        assert!((r.gflops - 2.0).abs() < 1e-9);
        // Queries only: 43 flops and 3 gathers each; flops bound at 1e9 queries/s per 10 GFLOP/s.
        let r = m.roofline(1.0, 0.0, 1e8);
        assert_eq!(r.bound, "flops");
        assert!((r.fraction - 0.43).abs() < 1e-12);
    }

    #[test]
    fn measured_ceilings_are_positive_and_finite() {
        let m = Machine::measure();
        assert!(m.measured_gflops.is_finite() && m.measured_gflops > 0.0);
        assert!(m.measured_ggathers.is_finite() && m.measured_ggathers > 0.0);
        assert!(m.threads >= 1 && m.build_simd_lanes >= 1);
    }
}

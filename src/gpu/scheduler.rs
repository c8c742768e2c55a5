//! The host scheduler: packs any number of instances into chunks that respect the adapter's
//! limits (bytes per storage binding, workgroups per dispatch dimension, a memory budget per
//! chunk), keeps two chunks in flight so one uploads and dispatches while the previous one is
//! read back, and returns results in input order.

use std::collections::VecDeque;
use std::ops::Range;

use super::readback::Staging;
use crate::error::{Error, Result};

/// Limits a chunk must respect.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ChunkLimits {
    /// Bytes per storage binding (lavapipe: 128 MiB).
    pub max_binding_bytes: u64,
    /// Instances (= workgroups) per dispatch.
    pub max_workgroups: u32,
    /// Bytes of all per-chunk buffers together.
    pub memory_budget: u64,
}

/// Default per-chunk memory budget: large enough to keep a GPU busy, small enough that two
/// chunks in flight fit beside the model buffers on any adapter.
pub const DEFAULT_MEMORY_BUDGET: u64 = 256 << 20;

impl ChunkLimits {
    pub fn from_device(device: &wgpu::Device) -> Self {
        let l = device.limits();
        ChunkLimits {
            max_binding_bytes: l.max_storage_buffer_binding_size,
            max_workgroups: l.max_compute_workgroups_per_dimension,
            memory_budget: DEFAULT_MEMORY_BUDGET,
        }
    }
}

/// Splits `0..n` into consecutive chunks. `cost(i, bytes)` adds the bytes instance `i` puts
/// into each of the kernel's per-chunk buffers (`bytes.len()` buffers). Fails with
/// [`Error::Limit`] when a single instance does not fit.
pub fn plan_chunks(
    n: usize,
    buffers: usize,
    limits: &ChunkLimits,
    mut cost: impl FnMut(usize, &mut [u64]),
) -> Result<Vec<Range<usize>>> {
    let mut chunks = Vec::new();
    let mut start = 0;
    let mut used = vec![0u64; buffers];
    let mut one = vec![0u64; buffers];
    for i in 0..n {
        one.iter_mut().for_each(|b| *b = 0);
        cost(i, &mut one);
        let fits = |used: &[u64], start: usize| {
            let count_ok = (i - start) < limits.max_workgroups as usize;
            let bind_ok = used
                .iter()
                .zip(&one)
                .all(|(u, o)| u + o <= limits.max_binding_bytes);
            let total: u64 = used.iter().zip(&one).map(|(u, o)| u + o).sum();
            count_ok && bind_ok && total <= limits.memory_budget
        };
        if !fits(&used, start) {
            if i == start {
                let (requested, max) = match one.iter().max() {
                    Some(&b) if b > limits.max_binding_bytes => (b, limits.max_binding_bytes),
                    _ => (one.iter().sum(), limits.memory_budget),
                };
                return Err(Error::Limit {
                    what: "bytes of one instance in a chunk",
                    requested,
                    max,
                });
            }
            chunks.push(start..i);
            start = i;
            used.iter_mut().for_each(|b| *b = 0);
            if !fits(&used, start) {
                let total = one.iter().sum();
                return Err(Error::Limit {
                    what: "bytes of one instance in a chunk",
                    requested: total,
                    max: limits.memory_budget.min(limits.max_binding_bytes),
                });
            }
        }
        used.iter_mut().zip(&one).for_each(|(u, o)| *u += o);
    }
    if start < n {
        chunks.push(start..n);
    }
    Ok(chunks)
}

/// A submitted chunk waiting for its readback.
pub struct InFlight<P> {
    pub range: Range<usize>,
    pub staging: Staging,
    pub submission: wgpu::SubmissionIndex,
    /// Whatever the finishing step needs besides the bytes.
    pub payload: P,
}

/// Runs `submit` on every chunk in order with at most two chunks in flight, and `finish` on
/// each chunk's output bytes; the results are concatenated in chunk (= input) order.
pub fn run_chunks<P, R>(
    device: &wgpu::Device,
    chunks: &[Range<usize>],
    mut submit: impl FnMut(Range<usize>) -> Result<InFlight<P>>,
    mut finish: impl FnMut(Range<usize>, P, Vec<Vec<u8>>) -> Result<Vec<R>>,
) -> Result<Vec<R>> {
    let mut out = Vec::new();
    let mut pending: VecDeque<InFlight<P>> = VecDeque::new();
    let mut drain = |f: InFlight<P>, out: &mut Vec<R>| -> Result<()> {
        let bytes = f.staging.read(device, f.submission)?;
        out.extend(finish(f.range, f.payload, bytes)?);
        Ok(())
    };
    for c in chunks {
        pending.push_back(submit(c.clone())?);
        if pending.len() > 1 {
            let f = pending.pop_front().expect("pending chunk");
            drain(f, &mut out)?;
        }
    }
    while let Some(f) = pending.pop_front() {
        drain(f, &mut out)?;
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn chunks_respect_every_limit() {
        let limits = ChunkLimits {
            max_binding_bytes: 100,
            max_workgroups: 3,
            memory_budget: 150,
        };
        let sizes = [10u64, 60, 30, 30, 90, 5, 5, 5, 5];
        let chunks = plan_chunks(sizes.len(), 2, &limits, |i, b| {
            b[0] = sizes[i];
            b[1] = 10;
        })
        .unwrap();
        assert_eq!(chunks, vec![0..3, 3..4, 4..7, 7..9]);
        for c in &chunks {
            assert!(c.len() <= 3);
            assert!(sizes[c.clone()].iter().sum::<u64>() <= 100);
        }
        let too_big = plan_chunks(1, 1, &limits, |_, b| b[0] = 101);
        assert!(matches!(
            too_big,
            Err(Error::Limit {
                requested: 101,
                max: 100,
                ..
            })
        ));
        assert!(plan_chunks(0, 1, &limits, |_, _| ()).unwrap().is_empty());
    }

    #[test]
    fn limits_are_inclusive_and_an_instance_that_fits_nowhere_is_an_error() {
        let limits = ChunkLimits {
            max_binding_bytes: 100,
            max_workgroups: 3,
            memory_budget: 150,
        };
        // Exactly max_binding_bytes in a buffer and exactly the budget in all: one chunk.
        let exact = plan_chunks(2, 2, &limits, |_, b| {
            b[0] = 50;
            b[1] = 25;
        })
        .unwrap();
        assert_eq!(exact, vec![0..2]);
        // Exactly max_workgroups instances per chunk.
        let counted = plan_chunks(7, 1, &limits, |_, b| b[0] = 1).unwrap();
        assert_eq!(counted, vec![0..3, 3..6, 6..7]);
        // One instance over the budget (each buffer within the binding limit).
        let over_budget = plan_chunks(1, 2, &limits, |_, b| {
            b[0] = 90;
            b[1] = 90;
        });
        assert!(matches!(
            over_budget,
            Err(Error::Limit {
                requested: 180,
                max: 150,
                ..
            })
        ));
        // A buffer of exactly max_binding_bytes fits its binding: over the budget in all, the
        // error names the budget, not the binding limit.
        let at_binding = plan_chunks(1, 2, &limits, |_, b| {
            b[0] = 100;
            b[1] = 60;
        });
        assert!(
            matches!(
                at_binding,
                Err(Error::Limit {
                    requested: 160,
                    max: 150,
                    ..
                })
            ),
            "{at_binding:?}"
        );
        // An instance that fits no chunk after others were packed: an error, not an empty
        // chunk or a chunk over the limits.
        let late = plan_chunks(3, 2, &limits, |i, b| {
            b[0] = [10, 10, 101][i];
            b[1] = 10;
        });
        assert!(
            matches!(
                late,
                Err(Error::Limit {
                    requested: 111,
                    max: 100,
                    ..
                })
            ),
            "{late:?}"
        );
    }
}

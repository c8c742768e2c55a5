//! Timestamp queries around each kernel's compute pass, for `certipose bench --backend gpu`
//! (docs/GPU.md): the GPU's own time per kernel, beside the host's wall time that includes
//! uploads, readbacks and scheduling. Only where the adapter supports `TIMESTAMP_QUERY`, and
//! only between [`GpuContext::start_profile`] and [`GpuContext::finish_profile`]; otherwise
//! passes carry no timestamp writes and nothing changes.

use std::sync::Mutex;

use super::readback::Staging;
use super::GpuContext;
use crate::error::Result;

/// Query slots: two per pass; a profile longer than that keeps the first passes only.
const CAPACITY: u32 = 4096;

/// The query set and which kernel each pair of slots belongs to.
pub struct Profiler {
    query_set: wgpu::QuerySet,
    state: Mutex<State>,
}

#[derive(Default)]
struct State {
    active: bool,
    /// The kernel of slot pair `i` (slots `2i`, `2i + 1`).
    passes: Vec<&'static str>,
}

/// GPU time of one kernel over a profile.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct KernelTime {
    pub kernel: &'static str,
    pub passes: usize,
    pub ms: f64,
}

impl Profiler {
    /// A profiler when `device` has timestamp queries.
    pub fn new(device: &wgpu::Device) -> Option<Profiler> {
        if !device.features().contains(wgpu::Features::TIMESTAMP_QUERY) {
            return None;
        }
        let query_set = device.create_query_set(&wgpu::QuerySetDescriptor {
            label: Some("certipose.timestamps"),
            ty: wgpu::QueryType::Timestamp,
            count: CAPACITY,
        });
        Some(Profiler {
            query_set,
            state: Mutex::new(State::default()),
        })
    }

    /// The timestamp writes of the next pass of `kernel`, while a profile is being taken.
    pub fn writes(&self, kernel: &'static str) -> Option<wgpu::ComputePassTimestampWrites<'_>> {
        let mut s = self.state.lock().expect("profiler state");
        let i = s.passes.len() as u32;
        if !s.active || 2 * i + 2 > CAPACITY {
            return None;
        }
        s.passes.push(kernel);
        Some(wgpu::ComputePassTimestampWrites {
            query_set: &self.query_set,
            beginning_of_pass_write_index: Some(2 * i),
            end_of_pass_write_index: Some(2 * i + 1),
        })
    }
}

impl GpuContext {
    /// Starts recording the GPU time of every kernel pass; false where the adapter has no
    /// timestamp queries.
    pub fn start_profile(&self) -> bool {
        let Some(p) = &self.profiler else {
            return false;
        };
        let mut s = p.state.lock().expect("profiler state");
        *s = State {
            active: true,
            passes: Vec::new(),
        };
        true
    }

    /// Ends the profile: the GPU time of each kernel's passes since [`Self::start_profile`],
    /// in the order kernels first ran (empty without timestamp queries). Call after the
    /// profiled work has been read back.
    pub fn finish_profile(&self) -> Result<Vec<KernelTime>> {
        let Some(p) = &self.profiler else {
            return Ok(Vec::new());
        };
        let passes = {
            let mut s = p.state.lock().expect("profiler state");
            s.active = false;
            std::mem::take(&mut s.passes)
        };
        if passes.is_empty() {
            return Ok(Vec::new());
        }
        let slots = 2 * passes.len() as u32;
        let bytes = 8 * slots as u64;
        let resolve = self.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("certipose.timestamps.resolve"),
            size: bytes,
            usage: wgpu::BufferUsages::QUERY_RESOLVE | wgpu::BufferUsages::COPY_SRC,
            mapped_at_creation: false,
        });
        let mut encoder = self
            .device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                label: Some("certipose.timestamps"),
            });
        encoder.resolve_query_set(&p.query_set, 0..slots, &resolve, 0);
        let staging = Staging::record(
            &self.device,
            &mut encoder,
            "certipose.timestamps.readback",
            &[(&resolve, bytes)],
        );
        let submission = self.queue.submit([encoder.finish()]);
        let data = staging.read(&self.device, submission)?;
        let ticks: Vec<u64> = data[0][..bytes as usize]
            .chunks_exact(8)
            .map(|b| u64::from_le_bytes(b.try_into().expect("8 bytes")))
            .collect();
        let ns_per_tick = f64::from(self.queue.get_timestamp_period());
        let mut out: Vec<KernelTime> = Vec::new();
        for (i, kernel) in passes.iter().enumerate() {
            let (begin, end) = (ticks[2 * i], ticks[2 * i + 1]);
            let ms = end.saturating_sub(begin) as f64 * ns_per_tick / 1e6;
            match out.iter_mut().find(|k| k.kernel == *kernel) {
                Some(k) => {
                    k.passes += 1;
                    k.ms += ms;
                }
                None => out.push(KernelTime {
                    kernel,
                    passes: 1,
                    ms,
                }),
            }
        }
        Ok(out)
    }
}

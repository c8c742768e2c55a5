//! Uploading chunk inputs and reading chunk outputs back: storage buffers from slices, and one
//! staging buffer per chunk that output buffers are copied into, mapped once the chunk's
//! submission is done.

use wgpu::util::DeviceExt;

use crate::error::{Error, Result};

/// A storage buffer holding `data` (at least 16 bytes: bindings may not be empty).
pub fn upload<T: bytemuck::Pod>(device: &wgpu::Device, label: &str, data: &[T]) -> wgpu::Buffer {
    let mut bytes: Vec<u8> = bytemuck::cast_slice(data).to_vec();
    if bytes.len() < 16 {
        bytes.resize(16, 0);
    }
    device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
        label: Some(label),
        contents: &bytes,
        usage: wgpu::BufferUsages::STORAGE,
    })
}

/// A zeroed read-write storage buffer of `bytes` (at least 16) that can be copied out.
pub fn output(device: &wgpu::Device, label: &str, bytes: u64) -> wgpu::Buffer {
    device.create_buffer(&wgpu::BufferDescriptor {
        label: Some(label),
        size: bytes.max(16).next_multiple_of(4),
        usage: wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_SRC,
        mapped_at_creation: false,
    })
}

/// Output buffers of one chunk copied into one staging buffer.
pub struct Staging {
    buffer: wgpu::Buffer,
    /// (offset, length) of each output inside `buffer`.
    parts: Vec<(u64, u64)>,
}

impl Staging {
    /// Records copies of the first `len` bytes of each `(buffer, len)` into a new staging buffer.
    pub fn record(
        device: &wgpu::Device,
        encoder: &mut wgpu::CommandEncoder,
        label: &str,
        outputs: &[(&wgpu::Buffer, u64)],
    ) -> Self {
        let mut parts = Vec::new();
        let mut size = 0u64;
        for (_, len) in outputs {
            let len = len.next_multiple_of(4);
            parts.push((size, len));
            size += len.next_multiple_of(wgpu::MAP_ALIGNMENT);
        }
        let buffer = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some(label),
            size: size.max(16),
            usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        for ((src, _), (offset, len)) in outputs.iter().zip(&parts) {
            if *len > 0 {
                encoder.copy_buffer_to_buffer(src, 0, &buffer, *offset, *len);
            }
        }
        Staging { buffer, parts }
    }

    /// Waits for `submission` and returns each output's bytes.
    pub fn read(
        self,
        device: &wgpu::Device,
        submission: wgpu::SubmissionIndex,
    ) -> Result<Vec<Vec<u8>>> {
        let (tx, rx) = std::sync::mpsc::channel();
        self.buffer
            .slice(..)
            .map_async(wgpu::MapMode::Read, move |r| {
                let _ = tx.send(r);
            });
        device
            .poll(wgpu::PollType::Wait {
                submission_index: Some(submission),
                timeout: None,
            })
            .map_err(|e| Error::Gpu(format!("poll: {e}")))?;
        rx.recv()
            .map_err(|_| Error::Gpu("readback callback dropped".into()))?
            .map_err(|e| Error::Gpu(format!("map readback: {e}")))?;
        let out = {
            let view = self
                .buffer
                .slice(..)
                .get_mapped_range()
                .map_err(|e| Error::Gpu(format!("mapped range: {e}")))?;
            self.parts
                .iter()
                .map(|(o, l)| view[*o as usize..(*o + *l) as usize].to_vec())
                .collect()
        };
        self.buffer.unmap();
        Ok(out)
    }
}

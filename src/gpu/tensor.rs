//! Tensors: named, shaped views of GPU storage buffers (f32 or u32 words).

use super::context::Gpu;
use super::{GpuError, Result};

/// A named, shaped range of a storage buffer holding 4-byte words
/// (f32, or u32 for index tensors such as a max-pool's argmax).
/// Cloning a tensor clones the handle, not the data.
#[derive(Clone, Debug)]
pub struct Tensor {
    pub name: String,
    pub shape: Vec<usize>,
    pub buffer: wgpu::Buffer,
    /// Byte offset of element 0 in `buffer` (a multiple of the adapter's
    /// `min_storage_buffer_offset_alignment`).
    pub offset: u64,
}

impl Tensor {
    /// Number of elements.
    pub fn numel(&self) -> usize {
        self.shape.iter().product()
    }
    /// Size in bytes.
    pub fn bytes(&self) -> u64 {
        (self.numel().max(1) * 4) as u64
    }
    /// The buffer range for a bind group entry.
    pub fn binding(&self) -> wgpu::BindingResource<'_> {
        wgpu::BindingResource::Buffer(wgpu::BufferBinding {
            buffer: &self.buffer,
            offset: self.offset,
            size: wgpu::BufferSize::new(self.bytes()),
        })
    }
    /// Same data, another shape with the same number of elements.
    pub fn reshape(&self, shape: &[usize]) -> Result<Tensor> {
        let n: usize = shape.iter().product();
        if n != self.numel() {
            return Err(GpuError::Shape {
                op: "reshape".into(),
                message: format!("tensor '{}' {:?} cannot become {:?}", self.name, self.shape, shape),
            });
        }
        Ok(Tensor { shape: shape.to_vec(), ..self.clone() })
    }
}

const USAGE: wgpu::BufferUsages =
    wgpu::BufferUsages::STORAGE.union(wgpu::BufferUsages::COPY_SRC).union(wgpu::BufferUsages::COPY_DST);

impl Gpu {
    /// Checks that a tensor of `bytes` fits one buffer and one storage binding.
    pub fn check_size(&self, name: &str, bytes: u64) -> Result<()> {
        let bind = self.limits.max_storage_buffer_binding_size as u64;
        if bytes > bind {
            return Err(GpuError::TooLarge {
                name: name.into(),
                bytes,
                limit_name: "max_storage_buffer_binding_size",
                limit: bind,
            });
        }
        if bytes > self.limits.max_buffer_size {
            return Err(GpuError::TooLarge {
                name: name.into(),
                bytes,
                limit_name: "max_buffer_size",
                limit: self.limits.max_buffer_size,
            });
        }
        Ok(())
    }

    fn raw_buffer(&self, name: &str, bytes: u64) -> Result<wgpu::Buffer> {
        self.check_size(name, bytes)?;
        self.scoped(|| {
            self.device.create_buffer(&wgpu::BufferDescriptor {
                label: Some(name),
                size: bytes.max(4).next_multiple_of(4),
                usage: USAGE,
                mapped_at_creation: false,
            })
        })
        .map_err(|message| GpuError::Allocation { name: name.into(), message })
    }

    /// A zero-filled tensor.
    pub fn tensor(&self, name: &str, shape: &[usize]) -> Result<Tensor> {
        let n: usize = shape.iter().product();
        let buffer = self.raw_buffer(name, (n.max(1) * 4) as u64)?;
        Ok(Tensor { name: name.into(), shape: shape.to_vec(), buffer, offset: 0 })
    }

    /// A tensor holding `data` (f32).
    pub fn tensor_from(&self, name: &str, shape: &[usize], data: &[f32]) -> Result<Tensor> {
        let t = self.tensor(name, shape)?;
        self.write(&t, data)?;
        Ok(t)
    }

    /// A tensor holding `data` as u32 words.
    pub fn tensor_from_u32(&self, name: &str, shape: &[usize], data: &[u32]) -> Result<Tensor> {
        let t = self.tensor(name, shape)?;
        self.write_words(&t, bytemuck::cast_slice(data))?;
        Ok(t)
    }

    /// Uploads f32 data (queued; takes effect before the next submit).
    pub fn write(&self, t: &Tensor, data: &[f32]) -> Result<()> {
        self.write_words(t, bytemuck::cast_slice(data))
    }

    fn write_words(&self, t: &Tensor, bytes: &[u8]) -> Result<()> {
        if bytes.len() as u64 != (t.numel() * 4) as u64 {
            return Err(GpuError::Shape {
                op: "upload".into(),
                message: format!(
                    "tensor '{}' {:?} holds {} elements, got {}",
                    t.name,
                    t.shape,
                    t.numel(),
                    bytes.len() / 4
                ),
            });
        }
        if !bytes.is_empty() {
            self.queue.write_buffer(&t.buffer, t.offset, bytes);
        }
        Ok(())
    }

    /// Reads a tensor back as f32 (waits for all submitted work).
    pub fn read(&self, t: &Tensor) -> Result<Vec<f32>> {
        Ok(bytemuck::cast_slice(&self.read_bytes(t)?).to_vec())
    }

    /// Reads a tensor back as u32 words.
    pub fn read_u32(&self, t: &Tensor) -> Result<Vec<u32>> {
        Ok(bytemuck::cast_slice(&self.read_bytes(t)?).to_vec())
    }

    fn read_bytes(&self, t: &Tensor) -> Result<Vec<u8>> {
        let size = (t.numel() * 4) as u64;
        if size == 0 {
            return Ok(Vec::new());
        }
        let err = |message: String| GpuError::Readback { name: t.name.clone(), message };
        // Reuse the last staging buffer when it is large enough (a training
        // loop reads its loss every few steps: no allocation per read).
        let staging = match self.take_staging(size) {
            Some(b) => b,
            None => self.device.create_buffer(&wgpu::BufferDescriptor {
                label: Some("readback"),
                size: size.next_multiple_of(wgpu::COPY_BUFFER_ALIGNMENT),
                usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
                mapped_at_creation: false,
            }),
        };
        let mut enc = self.device.create_command_encoder(&Default::default());
        enc.copy_buffer_to_buffer(&t.buffer, t.offset, &staging, 0, size);
        self.scoped(|| self.queue.submit([enc.finish()])).map_err(err)?;
        let (tx, rx) = std::sync::mpsc::channel();
        staging.map_async(wgpu::MapMode::Read, ..size, move |r| {
            let _ = tx.send(r);
        });
        self.wait()?;
        rx.recv().map_err(|e| err(e.to_string()))?.map_err(|e| err(e.to_string()))?;
        let data = staging.get_mapped_range(..size).map_err(|e| err(e.to_string()))?.to_vec();
        staging.unmap();
        self.keep_staging(staging);
        Ok(data)
    }
}

/// Many tensors packed into as few buffers as the binding limit allows, each
/// tensor aligned for binding. Parameters, their gradients and the two Adam
/// moments are four arenas of one layout, so that Adam and zero-grad touch
/// each chunk with one dispatch / one clear.
#[derive(Clone, Debug)]
pub struct Arena {
    /// One tensor per entry, in the order given.
    pub entries: Vec<Tensor>,
    /// Whole-buffer views (flat), the units of Adam and zero-grad.
    pub chunks: Vec<Tensor>,
    /// (chunk index, byte offset) of every entry, in entry order.
    pub placement: Vec<(usize, u64)>,
}

impl Arena {
    /// Lays out `entries` (name, shape) into chunks of at most the storage
    /// binding limit. A single entry larger than the limit is an error naming it.
    pub fn new(gpu: &Gpu, name: &str, entries: &[(String, Vec<usize>)]) -> Result<Arena> {
        let align = (gpu.limits.min_storage_buffer_offset_alignment as u64).max(4);
        let cap = gpu.limits.max_storage_buffer_binding_size as u64;
        let cap = cap.min(gpu.limits.max_buffer_size) / align * align;
        // Assign (chunk, offset) to every entry.
        let mut placed = Vec::with_capacity(entries.len());
        let mut sizes: Vec<u64> = vec![0];
        for (ename, shape) in entries {
            let bytes = (shape.iter().product::<usize>().max(1) * 4) as u64;
            gpu.check_size(&format!("{name}.{ename}"), bytes)?;
            let cur = sizes.last_mut().expect("one chunk");
            let off = cur.next_multiple_of(align);
            if off + bytes > cap && *cur > 0 {
                sizes.push(bytes);
                placed.push((sizes.len() - 1, 0));
            } else {
                *cur = off + bytes;
                placed.push((sizes.len() - 1, off));
            }
        }
        let buffers = sizes
            .iter()
            .enumerate()
            .map(|(i, &s)| gpu.raw_buffer(&format!("{name}#{i}"), s.next_multiple_of(align)))
            .collect::<Result<Vec<_>>>()?;
        let chunks = sizes
            .iter()
            .enumerate()
            .map(|(i, &s)| Tensor {
                name: format!("{name}#{i}"),
                shape: vec![(s.next_multiple_of(align) / 4) as usize],
                buffer: buffers[i].clone(),
                offset: 0,
            })
            .collect();
        let entries = entries
            .iter()
            .zip(&placed)
            .map(|((ename, shape), &(c, off))| Tensor {
                name: format!("{name}.{ename}"),
                shape: shape.clone(),
                buffer: buffers[c].clone(),
                offset: off,
            })
            .collect();
        Ok(Arena { entries, chunks, placement: placed })
    }

    /// A new zero-filled arena with the same layout (gradients, moments).
    pub fn like(gpu: &Gpu, other: &Arena, name: &str) -> Result<Arena> {
        let entries: Vec<(String, Vec<usize>)> = other
            .entries
            .iter()
            .map(|t| (t.name.split_once('.').map(|x| x.1).unwrap_or(&t.name).to_string(), t.shape.clone()))
            .collect();
        Arena::new(gpu, name, &entries)
    }
}

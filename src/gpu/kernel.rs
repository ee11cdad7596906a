//! Kernel launches planned once (pipeline + uniform + bind group), and plans:
//! ordered lists of launches recorded into one command encoder.
//!
//! Binding convention for every WGSL entry point: `@group(0) @binding(0)` is
//! the entry's uniform parameter struct, bindings `1..=n` are its tensors in
//! the order the Rust op passes them.

use bytemuck::Pod;

use super::context::Gpu;
use super::tensor::Tensor;
use super::{GpuError, Result};
use crate::shaders::Shader;

/// How many invocations a kernel launches.
#[derive(Clone, Copy, Debug)]
pub enum Grid {
    /// `n` invocations of a 1-D kernel with workgroup size `wg`; folded into
    /// 2-D when more than the per-dimension workgroup limit is needed. The
    /// shader computes its index as `gid.x + gid.y * nwg.x * WG`
    /// (`nwg` = `@builtin(num_workgroups)`) and returns when it is `>= n`.
    Threads { n: u64, wg: u32 },
    /// Explicit workgroup counts.
    Workgroups([u32; 3]),
}

/// Everything needed to plan one launch.
pub struct KernelSpec<'a, P: Pod> {
    pub label: String,
    pub shader: &'static Shader,
    pub entry: &'a str,
    /// Pipeline-overridable constants (workgroup sizes, tile sizes).
    pub constants: Vec<(&'a str, f64)>,
    pub params: P,
    pub tensors: Vec<&'a Tensor>,
    pub grid: Grid,
}

/// One planned dispatch: its pipeline, uniform parameters and bind group are
/// created once; dispatching it allocates nothing.
#[derive(Clone, Debug)]
pub struct Kernel {
    pub label: String,
    /// The WGSL entry point it runs.
    pub entry: String,
    /// The pipeline-overridable constants it was specialised with.
    pub constants: Vec<(String, f64)>,
    pipeline: wgpu::ComputePipeline,
    bind_group: wgpu::BindGroup,
    params: wgpu::Buffer,
    workgroups: [u32; 3],
}

impl Kernel {
    /// The value of the overridable constant `name` it was specialised with.
    pub fn constant(&self, name: &str) -> Option<f64> {
        self.constants.iter().find(|(k, _)| k == name).map(|&(_, v)| v)
    }

    /// Records the dispatch into an open compute pass.
    pub fn dispatch(&self, pass: &mut wgpu::ComputePass<'_>) {
        self.dispatch_groups(pass, self.workgroups);
    }

    /// Records this kernel over `groups` workgroups instead of its own grid
    /// (none when its own grid is empty).
    fn dispatch_groups(&self, pass: &mut wgpu::ComputePass<'_>, groups: [u32; 3]) {
        if self.workgroups.contains(&0) {
            return;
        }
        pass.set_pipeline(&self.pipeline);
        pass.set_bind_group(0, &self.bind_group, &[]);
        pass.dispatch_workgroups(groups[0], groups[1], groups[2]);
    }
    /// Rewrites the uniform parameters (e.g. Adam's step or a dropout seed);
    /// queued, so it takes effect at the next submit.
    pub fn set_params<P: Pod>(&self, gpu: &Gpu, params: &P) {
        gpu.queue.write_buffer(&self.params, 0, bytemuck::bytes_of(params));
    }
    pub fn workgroups(&self) -> [u32; 3] {
        self.workgroups
    }
}

impl Gpu {
    /// Plans a launch: validates sizes, builds (or reuses) the pipeline,
    /// creates the uniform and the bind group. Errors name the kernel.
    pub fn kernel<P: Pod>(&self, spec: KernelSpec<'_, P>) -> Result<Kernel> {
        let workgroups = match spec.grid {
            Grid::Workgroups(w) => w,
            Grid::Threads { n, wg } => {
                let groups = n.div_ceil(wg as u64);
                let max = self.limits.max_compute_workgroups_per_dimension as u64;
                let x = groups.min(max);
                let y = if x == 0 { 0 } else { groups.div_ceil(x) };
                if y > max {
                    return Err(GpuError::Kernel {
                        kernel: spec.label,
                        message: format!("{n} invocations exceed the adapter's dispatch limit"),
                    });
                }
                [x as u32, y.max(if n == 0 { 0 } else { 1 }) as u32, 1]
            }
        };
        for (i, &w) in workgroups.iter().enumerate() {
            if w > self.limits.max_compute_workgroups_per_dimension {
                return Err(GpuError::Kernel {
                    kernel: spec.label.clone(),
                    message: format!(
                        "{w} workgroups in dimension {i} exceed the adapter's limit of {}",
                        self.limits.max_compute_workgroups_per_dimension
                    ),
                });
            }
        }
        for t in &spec.tensors {
            self.check_size(&t.name, t.bytes())?;
        }
        let pipeline = self.pipeline(spec.shader, spec.entry, &spec.constants)?;
        let label = spec.label;
        let kerr = |message: String| GpuError::Kernel { kernel: label.clone(), message };
        let (params, bind_group) = self
            .scoped(|| {
                use wgpu::util::DeviceExt;
                let params = self.device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
                    label: Some(&label),
                    contents: bytemuck::bytes_of(&spec.params),
                    usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
                });
                let mut entries = vec![wgpu::BindGroupEntry { binding: 0, resource: params.as_entire_binding() }];
                for (i, t) in spec.tensors.iter().enumerate() {
                    entries.push(wgpu::BindGroupEntry { binding: i as u32 + 1, resource: t.binding() });
                }
                let layout = pipeline.get_bind_group_layout(0);
                let bind_group = self.device.create_bind_group(&wgpu::BindGroupDescriptor {
                    label: Some(&label),
                    layout: &layout,
                    entries: &entries,
                });
                (params, bind_group)
            })
            .map_err(kerr)?;
        let constants = spec.constants.iter().map(|&(k, v)| (k.to_string(), v)).collect();
        Ok(Kernel { label, entry: spec.entry.to_string(), constants, pipeline, bind_group, params, workgroups })
    }

    /// Records and submits a plan in one command buffer, then waits.
    pub fn run(&self, plan: &Plan) -> Result<()> {
        self.submit(plan)?;
        self.wait()
    }

    /// Records and submits a plan in one command buffer without waiting.
    pub fn submit(&self, plan: &Plan) -> Result<()> {
        self.scoped(|| {
            let mut enc = self.device.create_command_encoder(&Default::default());
            plan.record(&mut enc);
            self.queue.submit([enc.finish()]);
        })
        .map_err(|message| GpuError::Submit { message })
    }

    /// Dispatches one workgroup of every kernel of `plan`, last kernel first,
    /// and waits (other steps are skipped): a driver that compiles each
    /// pipeline at its first dispatch (llvmpipe) has then compiled them all,
    /// in the order opposite to the plan's own first run. What the kernels
    /// write is meaningless; use it on a device of its own
    /// (`train::prewarm`).
    pub fn compile_plan(&self, plan: &Plan) -> Result<()> {
        self.scoped(|| {
            let mut enc = self.device.create_command_encoder(&Default::default());
            {
                let mut pass = enc.begin_compute_pass(&Default::default());
                for s in plan.steps.iter().rev() {
                    if let Step::Kernel(k) = s {
                        k.dispatch_groups(&mut pass, [1, 1, 1]);
                    }
                }
            }
            self.queue.submit([enc.finish()]);
        })
        .map_err(|message| GpuError::Submit { message })?;
        self.wait()
    }

    /// Runs a single kernel (tests and one-off launches).
    pub fn run_kernel(&self, k: &Kernel) -> Result<()> {
        self.run(&Plan { steps: vec![Step::Kernel(k.clone())] })
    }

    /// Times every kernel step of `plan` with GPU timestamps (one pass per
    /// kernel), `reps` times; returns per-step median nanoseconds (0 for
    /// non-kernel steps). `None` when the adapter has no timestamp queries.
    pub fn time_plan(&self, plan: &Plan, reps: usize) -> Result<Option<Vec<f64>>> {
        if !self.features.contains(wgpu::Features::TIMESTAMP_QUERY) {
            return Ok(None);
        }
        let n = plan.steps.len();
        // Query slots 2j, 2j+1 belong to the j-th kernel step.
        let kernel_steps: Vec<usize> = (0..n).filter(|&i| matches!(plan.steps[i], Step::Kernel(_))).collect();
        let count = (2 * kernel_steps.len()).max(2) as u32;
        let qs = self.device.create_query_set(&wgpu::QuerySetDescriptor {
            label: Some("timestamps"),
            ty: wgpu::QueryType::Timestamp,
            count,
        });
        let resolve = self.tensor("timestamps", &[2 * count as usize])?;
        let resolve_buf = self.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("timestamps-resolve"),
            size: 8 * count as u64,
            usage: wgpu::BufferUsages::QUERY_RESOLVE | wgpu::BufferUsages::COPY_SRC,
            mapped_at_creation: false,
        });
        let period = self.queue.get_timestamp_period() as f64;
        let mut samples: Vec<Vec<f64>> = vec![Vec::with_capacity(reps); n];
        for _ in 0..reps {
            self.scoped(|| {
                let mut enc = self.device.create_command_encoder(&Default::default());
                let mut j = 0u32;
                for s in &plan.steps {
                    match s {
                        Step::Kernel(k) => {
                            let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor {
                                label: Some(&k.label),
                                timestamp_writes: Some(wgpu::ComputePassTimestampWrites {
                                    query_set: &qs,
                                    beginning_of_pass_write_index: Some(2 * j),
                                    end_of_pass_write_index: Some(2 * j + 1),
                                }),
                            });
                            k.dispatch(&mut pass);
                            j += 1;
                        }
                        other => other.record_outside_pass(&mut enc),
                    }
                }
                if j > 0 {
                    enc.resolve_query_set(&qs, 0..2 * j, &resolve_buf, 0);
                    enc.copy_buffer_to_buffer(&resolve_buf, 0, &resolve.buffer, 0, 16 * j as u64);
                }
                self.queue.submit([enc.finish()]);
            })
            .map_err(|message| GpuError::Submit { message })?;
            let words = self.read_u32(&resolve)?;
            let stamp = |q: usize| words[2 * q] as u64 | ((words[2 * q + 1] as u64) << 32);
            for i in 0..n {
                let t = match kernel_steps.iter().position(|&s| s == i) {
                    Some(j) => stamp(2 * j + 1).saturating_sub(stamp(2 * j)) as f64 * period,
                    None => 0.0,
                };
                samples[i].push(t);
            }
        }
        Ok(Some(samples.into_iter().map(|v| median(v)).collect()))
    }
}

fn median(mut v: Vec<f64>) -> f64 {
    if v.is_empty() {
        return 0.0;
    }
    v.sort_by(|a, b| a.total_cmp(b));
    v[v.len() / 2]
}

/// One step of a plan.
#[derive(Clone, Debug)]
pub enum Step {
    Kernel(Kernel),
    /// Fill a tensor with zeros (`clear_buffer`).
    Clear(Tensor),
    /// Copy `src` into `dst` (same number of elements).
    Copy {
        src: Tensor,
        dst: Tensor,
    },
}

impl Step {
    fn record_outside_pass(&self, enc: &mut wgpu::CommandEncoder) {
        match self {
            Step::Kernel(_) => {}
            Step::Clear(t) => enc.clear_buffer(&t.buffer, t.offset, Some(t.bytes())),
            Step::Copy { src, dst } => {
                enc.copy_buffer_to_buffer(&src.buffer, src.offset, &dst.buffer, dst.offset, src.bytes())
            }
        }
    }
}

/// An ordered list of steps, recorded into one encoder: consecutive kernels
/// share one compute pass (wgpu orders dispatches and inserts the barriers).
#[derive(Clone, Debug, Default)]
pub struct Plan {
    pub steps: Vec<Step>,
}

impl From<Kernel> for Plan {
    fn from(k: Kernel) -> Plan {
        Plan { steps: vec![Step::Kernel(k)] }
    }
}

impl Plan {
    pub fn new() -> Self {
        Self::default()
    }

    /// The entry points the plan's kernels run, each once, in order (the
    /// route an op took: `bench kernels` prints it).
    pub fn entry_points(&self) -> Vec<&str> {
        let mut out: Vec<&str> = Vec::new();
        for s in &self.steps {
            if let Step::Kernel(k) = s {
                if !out.contains(&k.entry.as_str()) {
                    out.push(&k.entry);
                }
            }
        }
        out
    }
    pub fn push(&mut self, k: Kernel) -> &mut Self {
        self.steps.push(Step::Kernel(k));
        self
    }
    pub fn clear(&mut self, t: &Tensor) -> &mut Self {
        self.steps.push(Step::Clear(t.clone()));
        self
    }
    pub fn extend(&mut self, other: Plan) -> &mut Self {
        self.steps.extend(other.steps);
        self
    }
    /// Appends a kernel or a whole plan.
    pub fn add(&mut self, part: impl Into<Plan>) -> &mut Self {
        self.extend(part.into())
    }
    /// The kernels of this plan, in order.
    pub fn kernels(&self) -> impl Iterator<Item = &Kernel> {
        self.steps.iter().filter_map(|s| match s {
            Step::Kernel(k) => Some(k),
            _ => None,
        })
    }
    /// Records all steps into `enc`.
    pub fn record(&self, enc: &mut wgpu::CommandEncoder) {
        let mut i = 0;
        while i < self.steps.len() {
            if let Step::Kernel(_) = &self.steps[i] {
                let mut pass =
                    enc.begin_compute_pass(&wgpu::ComputePassDescriptor { label: None, timestamp_writes: None });
                while let Some(Step::Kernel(k)) = self.steps.get(i) {
                    k.dispatch(&mut pass);
                    i += 1;
                }
            } else {
                self.steps[i].record_outside_pass(enc);
                i += 1;
            }
        }
    }
}

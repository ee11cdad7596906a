//! Parameters: declared by layers at construction, then allocated in arenas
//! (values, gradients, Adam moments, and non-trainable buffers such as batch
//! norm running statistics) so that Adam and zero-grad touch whole chunks.

use crate::gpu::{Arena, Gpu, Result, Tensor};
use crate::rng::Rng;

/// How a parameter is initialised on the host.
#[derive(Clone, Copy, Debug)]
pub enum Init {
    /// U(-1/sqrt(fan_in), 1/sqrt(fan_in)): PyTorch's default for conv and
    /// linear weights and biases.
    FanIn(usize),
    Const(f32),
    Uniform(f32, f32),
}

/// Index of a trainable parameter.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ParamId(pub usize);
/// Index of a non-trainable buffer (running statistics).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct BufferId(pub usize);

#[derive(Clone, Debug)]
pub struct Decl {
    /// PyTorch-style dotted name, e.g. `encoder.conv1.weight`.
    pub name: String,
    pub shape: Vec<usize>,
    pub init: Init,
}

/// Parameter and buffer declarations, in declaration order.
#[derive(Clone, Debug, Default)]
pub struct ParamSet {
    pub params: Vec<Decl>,
    pub buffers: Vec<Decl>,
}

impl ParamSet {
    pub fn new() -> Self {
        Self::default()
    }
    pub fn param(&mut self, name: &str, shape: &[usize], init: Init) -> ParamId {
        self.params.push(Decl { name: name.into(), shape: shape.to_vec(), init });
        ParamId(self.params.len() - 1)
    }
    pub fn buffer(&mut self, name: &str, shape: &[usize], init: Init) -> BufferId {
        self.buffers.push(Decl { name: name.into(), shape: shape.to_vec(), init });
        BufferId(self.buffers.len() - 1)
    }
    /// Number of trainable scalars.
    pub fn count(&self) -> usize {
        self.params.iter().map(|d| d.shape.iter().product::<usize>()).sum()
    }
}

/// Allocated parameters: four arenas of one layout plus the buffers.
pub struct Params {
    pub set: ParamSet,
    pub values: Arena,
    pub grads: Arena,
    pub adam_m: Arena,
    pub adam_v: Arena,
    pub buffers: Option<Arena>,
}

fn init_values(d: &Decl, rng: &mut Rng) -> Vec<f32> {
    let n: usize = d.shape.iter().product();
    match d.init {
        Init::FanIn(fan_in) => {
            let b = 1.0 / (fan_in.max(1) as f64).sqrt();
            (0..n).map(|_| rng.range(-b, b) as f32).collect()
        }
        Init::Const(c) => vec![c; n],
        Init::Uniform(lo, hi) => rng.vec_f32(n, lo, hi),
    }
}

impl Params {
    /// Allocates and initialises every declared parameter (seeded).
    pub fn allocate(gpu: &Gpu, set: ParamSet, seed: u64) -> Result<Params> {
        let entries: Vec<(String, Vec<usize>)> = set.params.iter().map(|d| (d.name.clone(), d.shape.clone())).collect();
        let values = Arena::new(gpu, "param", &entries)?;
        let grads = Arena::new(gpu, "grad", &entries)?;
        let adam_m = Arena::new(gpu, "adam_m", &entries)?;
        let adam_v = Arena::new(gpu, "adam_v", &entries)?;
        let mut rng = Rng::new(seed);
        for (d, t) in set.params.iter().zip(&values.entries) {
            gpu.write(t, &init_values(d, &mut rng))?;
        }
        let buffers = if set.buffers.is_empty() {
            None
        } else {
            let e: Vec<(String, Vec<usize>)> = set.buffers.iter().map(|d| (d.name.clone(), d.shape.clone())).collect();
            let a = Arena::new(gpu, "buffer", &e)?;
            for (d, t) in set.buffers.iter().zip(&a.entries) {
                gpu.write(t, &init_values(d, &mut rng))?;
            }
            Some(a)
        };
        Ok(Params { set, values, grads, adam_m, adam_v, buffers })
    }
    pub fn value(&self, id: ParamId) -> &Tensor {
        &self.values.entries[id.0]
    }
    pub fn grad(&self, id: ParamId) -> &Tensor {
        &self.grads.entries[id.0]
    }
    pub fn buffer(&self, id: BufferId) -> &Tensor {
        &self.buffers.as_ref().expect("buffers declared").entries[id.0]
    }
    /// The declared name of a buffer (`<layer>.running_mean`, ...).
    pub fn buffer_name(&self, id: BufferId) -> &str {
        &self.set.buffers[id.0].name
    }
    /// The buffer declared under `name`, if any.
    pub fn buffer_named(&self, name: &str) -> Option<BufferId> {
        self.set.buffers.iter().position(|d| d.name == name).map(BufferId)
    }
    /// Uploads host values for one parameter (loading weights, tests).
    pub fn set_value(&self, gpu: &Gpu, id: ParamId, data: &[f32]) -> Result<()> {
        gpu.write(self.value(id), data)
    }
}

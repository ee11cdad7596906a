//! Halves a cold start on llvmpipe. llvmpipe compiles each compute pipeline
//! at its first dispatch, one after another on its queue thread, so a first
//! training step waits for every kernel of the plan to compile
//! (docs/performance.md, "Cold start and pipeline compiles"). With
//! `train.prewarm` (the default), a background thread opens a second device
//! on the same adapter, plans the same step (and the preview forward) there
//! and dispatches one workgroup of each kernel, last kernel first
//! ([`Gpu::compile_plan`]), while the run's own first step compiles from the
//! first kernel on. Both store what they compile in Mesa's shader cache, so
//! each finds there what the other has done once they have crossed. The
//! second device shares no buffer with the run: its values are meaningless
//! and the run's are unchanged. Off on other adapters (their drivers compile
//! when the pipeline is created) and when Mesa's shader cache is disabled.
//! It holds a second copy of the step's tensors while it works.

use std::thread::JoinHandle;

use super::step::PerceptualNet;
use super::TrainConfig;
use crate::gpu::Gpu;
use crate::model::forward::NvsEval;

/// Whether a prewarm would help on `gpu`: a CPU adapter whose driver keeps
/// a shader cache (`MESA_SHADER_CACHE_DISABLE` unset or false).
pub fn useful(gpu: &Gpu) -> bool {
    let disabled = std::env::var("MESA_SHADER_CACHE_DISABLE")
        .map(|v| matches!(v.trim().to_ascii_lowercase().as_str(), "1" | "true" | "yes"))
        .unwrap_or(false);
    gpu.info.is_software && !disabled
}

/// Starts the prewarm of `cfg`'s training step (batch `cfg.batch.size`) and
/// of a preview forward of `preview_rows` samples (0: none) when
/// `cfg.train.prewarm` is on and [`useful`]; `None` otherwise. The thread
/// never fails the run: an error ends it with a note on stderr.
pub fn spawn(gpu: &Gpu, cfg: &TrainConfig, preview_rows: usize) -> Option<JoinHandle<()>> {
    if !(cfg.train.prewarm && useful(gpu)) {
        return None;
    }
    let (twin, cfg) = (gpu.twin.clone(), cfg.clone());
    let handle = std::thread::Builder::new().name("prewarm".into()).spawn(move || {
        if let Err(e) = compile(&twin, &cfg, preview_rows) {
            eprintln!("note: the pipeline prewarm stopped ({e}); training is not affected (train.prewarm = false turns it off)");
        }
    });
    handle.ok()
}

fn compile(twin: &crate::gpu::AdapterRequest, cfg: &TrainConfig, preview_rows: usize) -> Result<(), String> {
    let gpu = Gpu::new(twin).map_err(|e| e.to_string())?;
    let perceptual = match cfg.loss.perceptual_file() {
        Some(p) => Some(PerceptualNet::load(&gpu, &p, &cfg.loss).map_err(|e| e.to_string())?),
        None => None,
    };
    let st = cfg.plan_step(&gpu, perceptual).map_err(|e| e.to_string())?;
    gpu.compile_plan(&st.step.plan).map_err(|e| e.to_string())?;
    if preview_rows > 0 {
        let eval = NvsEval::new(&gpu, &cfg.model, &st.params, preview_rows).map_err(|e| e.to_string())?;
        gpu.compile_plan(eval.plan()).map_err(|e| e.to_string())?;
    }
    Ok(())
}

//! The NVS network and our trainer's step (`train::step::NvsStep`) against
//! PyTorch (tools/golden_nvs.py; the network twin is tools/nvs_torch.py): 10
//! Adam steps from the golden's weights on its fixed batch, checking every
//! step's total / pixel / perceptual loss, every parameter gradient of step 1,
//! the step-1 output and batch-norm running statistics, and a few parameters
//! and running variances after step 10. Three cases: configs/tiny.toml's model
//! (dropout 0) with pixel L1 + perceptual "code" (weight 2, the width-8 ResNet
//! of tests/data/resnet_tiny.safetensors); the variant no_3d_latent +
//! background "none" + bilinear_then_transposed with pixel L2; and the "no
//! appearance" ablation (appearance = 0) with pixel L1.
//!
//! The goldens are float64 runs from float32 weights and inputs, so the
//! differences are our float32 rounding. Their seeds were chosen so that the
//! 10-step trajectory is well-conditioned (f32-sized weight noise moves the
//! losses by < 3e-6; see the script: with other seeds a ReLU pre-activation
//! within ~1e-6 of zero flips, and later losses move by up to 1e-3).
//!
//! Measured on llvmpipe (max over both cases) and the tolerances [`TOL`]:
//! | quantity | PyTorch f32 vs f64 | ours vs f64 | tolerance |
//! |---|---|---|---|
//! | losses, 10 steps (relative) | 1.7e-7 | 5.0e-7 | 2e-5 |
//! | step-1 gradients (of each tensor's max abs) | 4.3e-6 | 5.4e-6 | 5e-5 |
//! | pre-BN conv biases, zero analytically (of the weight's max grad) | 3.4e-6 | 5.3e-6 | 1e-4 |
//! | step-1 output, running stats (of max abs) | 6.2e-7 | 7.1e-7 | 1e-5 |
//! | parameters after 10 steps (absolute; lr = 1e-3) | 1.1e-6 | 3.3e-6 | 5e-5 |
//!
//! The tolerances catch e.g. a 2 % error in the learning rate (step-2 loss off
//! by 1.3e-4..1.9e-4), transposed rotations (step-1 loss off by 1.6e-4..7.5e-4)
//! or an identity appearance swap (1.4e-4..3.3e-4), each tried by hand.

mod common;
use common::*;
use std::collections::BTreeMap;
use std::path::Path;

use geoaware::gpu::Gpu;
use geoaware::model::forward::HostBatch;
use geoaware::model::nvs::{NvsConfig, NvsModel};
use geoaware::nn::checkpoint::{load_weights, safetensors};
use geoaware::nn::ParamSet;
use geoaware::run::config::{LossConfig, Perceptual, PerceptualNetKind, PixelLoss};
use geoaware::train::step::{NvsStep, PerceptualNet};

const MAIN: &str = "tests/data/nvs_golden.safetensors";
const VARIANT: &str = "tests/data/nvs_golden_variant.safetensors";
const NOAPP: &str = "tests/data/nvs_golden_noapp.safetensors";
const RESNET: &str = "tests/data/resnet_tiny.safetensors";
const STEPS: usize = 10;

struct Golden {
    path: &'static str,
    st: safetensors::SafeTensors,
    cfg: NvsConfig,
    batch: usize,
}

impl Golden {
    fn read(path: &'static str) -> Golden {
        let st = safetensors::read(Path::new(path)).unwrap();
        let cfg: NvsConfig = serde_json::from_str(&st.metadata["config"]).unwrap();
        let batch = st.tensors["input.images"].0[0];
        assert_eq!(st.metadata["steps"], STEPS.to_string());
        Golden { path, st, cfg, batch }
    }
    fn get(&self, name: &str) -> &[f32] {
        &self.st.tensors.get(name).unwrap_or_else(|| panic!("golden lacks {name}")).1
    }
    fn get64(&self, name: &str) -> Vec<f64> {
        to64(self.get(name))
    }
    fn meta(&self, key: &str) -> &str {
        &self.st.metadata[key]
    }
}

/// What a training run produced (read back from the device).
struct Run {
    losses: Vec<f32>,
    pixel: Vec<f32>,
    perceptual: Vec<f32>,
    /// Step-1 gradient of every parameter, by name.
    grads: BTreeMap<String, Vec<f32>>,
    /// Every buffer after step 1, by name.
    buffers1: BTreeMap<String, Vec<f32>>,
    /// Step-1 output.
    output1: Vec<f32>,
    /// Every parameter and buffer after the last step, by name.
    after: BTreeMap<String, Vec<f32>>,
}

fn named(gpu: &Gpu, names: &[geoaware::nn::params::Decl], ts: &[geoaware::gpu::Tensor]) -> BTreeMap<String, Vec<f32>> {
    names.iter().zip(ts).map(|(d, t)| (d.name.clone(), gpu.read(t).unwrap())).collect()
}

/// Plans our trainer's step (`NvsStep`: zero-grad, forward, pixel loss,
/// perceptual loss, backward, Adam) for the golden's config and loss, loads
/// the golden weights and runs the steps on the golden batch.
fn run_steps(gpu: &Gpu, g: &Golden) -> Run {
    let pixel = match g.meta("pixel") {
        "l1" => PixelLoss::L1,
        "l2" => PixelLoss::L2,
        p => panic!("pixel loss {p}"),
    };
    let weight: f32 = g.meta("perceptual_weight").parse().unwrap();
    let perceptual = match g.meta("perceptual") {
        "None" | "code" => Perceptual::Code,
        "paper" => Perceptual::Paper,
        p => panic!("perceptual loss {p}"),
    };
    let on = g.meta("perceptual") != "None";
    let loss_cfg = LossConfig {
        pixel,
        perceptual,
        perceptual_weight: weight,
        perceptual_net: PerceptualNetKind::ResNet18,
        perceptual_weights: if on { RESNET.to_string() } else { String::new() },
        ..LossConfig::default()
    };
    let net = on.then(|| PerceptualNet::load(gpu, Path::new(RESNET), &loss_cfg).unwrap());
    let lr: f32 = g.meta("lr").parse().unwrap();
    let mut st = NvsStep::new(gpu, &g.cfg, &loss_cfg, net, g.batch, lr, &[], 7).unwrap();
    let report = load_weights(gpu, Path::new(g.path), &st.params, &[("weights.", "")]).unwrap();
    assert!(report.missing.is_empty(), "{report}");
    assert!(!report.unused.iter().any(|n| n.starts_with("weights.")), "{report}");
    let hb = HostBatch {
        images: g.get("input.images").to_vec(),
        targets: g.get("input.targets").to_vec(),
        backgrounds: g.get("input.backgrounds").to_vec(),
        rotations: g.get("input.rotations").to_vec(),
        perm: g.get("input.perm").iter().map(|&v| v as u32).collect(),
    };
    st.upload(gpu, &hb).unwrap();

    let mut r = Run {
        losses: vec![],
        pixel: vec![],
        perceptual: vec![],
        grads: BTreeMap::new(),
        buffers1: BTreeMap::new(),
        output1: vec![],
        after: BTreeMap::new(),
    };
    for k in 0..STEPS {
        st.run(gpu).unwrap();
        let l = st.read_losses(gpu).unwrap();
        r.losses.push(l.total);
        r.pixel.push(l.pixel);
        r.perceptual.push(l.perceptual);
        if k == 0 {
            // Adam does not clear the gradients: they are step 1's.
            let p = &st.params;
            r.grads = named(gpu, &p.set.params, &p.grads.entries);
            r.buffers1 = named(gpu, &p.set.buffers, &p.buffers.as_ref().unwrap().entries);
            r.output1 = gpu.read(&st.output).unwrap();
        }
    }
    let p = &st.params;
    r.after = named(gpu, &p.set.params, &p.values.entries);
    r.after.extend(named(gpu, &p.set.buffers, &p.buffers.as_ref().unwrap().entries));
    r
}

/// `max |got - want| / max |want|`.
fn scaled_err(got: &[f32], want: &[f64]) -> f64 {
    let scale = want.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    let d = got.iter().zip(want).fold(0.0f64, |m, (&a, &b)| m.max((a as f64 - b).abs()));
    d / scale.max(1e-30)
}

fn max_abs(v: &[f64]) -> f64 {
    v.iter().fold(0.0f64, |m, x| m.max(x.abs()))
}

/// Tolerances (measured errors in the module docs).
struct Tol {
    /// Relative, every step's total, pixel and perceptual loss.
    loss: f64,
    /// Of each tensor's max |gradient|, every step-1 gradient element.
    grad: f64,
    /// Zero-gradient biases (convs before batch norm): |g| <= this * max |g| of the weight.
    zero_grad: f64,
    /// Of each tensor's max |value|: the step-1 output and running statistics.
    forward: f64,
    /// Absolute, parameters and running variances after the last step.
    after: f64,
}

fn check(g: &Golden, r: &Run, tol: &Tol) {
    let want_l = g.get64("losses");
    let want_p = g.get64("pixel_losses");
    let want_q = g.get64("perceptual_losses");
    let spread = g.get64("spread.losses");
    let mut worst_l = 0.0f64;
    for k in 0..STEPS {
        let terms = [
            ("loss", r.losses[k], want_l[k]),
            ("pixel loss", r.pixel[k], want_p[k]),
            ("perceptual loss", r.perceptual[k], want_q[k]),
        ];
        for (what, got, want) in terms {
            if want == 0.0 {
                assert_eq!(got, 0.0, "step {}: {what} should be off", k + 1);
                continue;
            }
            let e = (got as f64 - want).abs() / want.abs();
            worst_l = worst_l.max(e);
            assert!(e <= tol.loss, "step {}: {what} {got} vs torch {want} (rel {e:.2e} > {:.0e})", k + 1, tol.loss);
        }
    }
    eprintln!(
        "{}: losses {:?}\n  torch {:?}\n  max rel error {worst_l:.2e} (golden's noise spread up to {:.2e})",
        g.path,
        r.losses,
        g.get("losses"),
        max_abs(&spread)
    );

    let mut worst = (0.0f64, String::new());
    let mut worst_zero = (0.0f64, String::new());
    for (name, got) in &r.grads {
        let want = g.get64(&format!("grad.{name}"));
        assert_eq!(got.len(), want.len(), "grad.{name}");
        if max_abs(&want) < 1e-12 {
            // A bias followed by training-mode batch norm: zero analytically.
            let wname = name.replace(".bias", ".weight");
            let scale = max_abs(&g.get64(&format!("grad.{wname}")));
            let e = got.iter().fold(0.0f64, |m, &v| m.max((v as f64).abs())) / scale;
            assert!(e <= tol.zero_grad, "grad.{name}: |g| up to {e:.2e} x max|grad.{wname}|, expected ~0");
            if e > worst_zero.0 {
                worst_zero = (e, name.clone());
            }
            continue;
        }
        let scale = max_abs(&want);
        assert_close(&format!("grad.{name}"), got, &want, tol.grad * scale, 0.0);
        let e = scaled_err(got, &want);
        if e > worst.0 {
            worst = (e, name.clone());
        }
    }
    let golden_grads = g.st.tensors.keys().filter(|k| k.starts_with("grad.")).count();
    assert_eq!(r.grads.len(), golden_grads, "every golden gradient is a parameter of ours and vice versa");
    eprintln!(
        "step-1 gradients ({} tensors): max error {:.2e} of max|g| ({}); zero-gradient biases up to {:.2e} ({})",
        r.grads.len(),
        worst.0,
        worst.1,
        worst_zero.0,
        worst_zero.1
    );

    let want = g.get64("forward.output");
    assert_close("step-1 output", &r.output1, &want, tol.forward * max_abs(&want), 0.0);
    let mut worst_b = (scaled_err(&r.output1, &want), "output".to_string());
    let mut nbuf = 0;
    for (name, (_, want)) in g.st.tensors.iter().filter_map(|(k, v)| k.strip_prefix("buffers1.").map(|n| (n, v))) {
        let got = r.buffers1.get(name).unwrap_or_else(|| panic!("no buffer {name}"));
        let want = to64(want);
        assert_close(&format!("step-1 {name}"), got, &want, tol.forward * max_abs(&want), 0.0);
        let e = scaled_err(got, &want);
        if e > worst_b.0 {
            worst_b = (e, name.to_string());
        }
        nbuf += 1;
    }
    assert_eq!(nbuf, r.buffers1.len(), "every running statistic is in the golden");
    eprintln!("step-1 output and {nbuf} running statistics: max error {:.2e} of max|value| ({})", worst_b.0, worst_b.1);

    let mut worst_a = (0.0f64, String::new());
    for (name, (_, want)) in g.st.tensors.iter().filter_map(|(k, v)| k.strip_prefix("after.").map(|n| (n, v))) {
        let got = r.after.get(name).unwrap_or_else(|| panic!("no parameter / buffer {name}"));
        assert_close(&format!("{name} after {STEPS} steps"), got, &to64(want), tol.after, 0.0);
        let e = got.iter().zip(want).fold(0.0f64, |m, (&a, &b)| m.max((a as f64 - b as f64).abs()));
        if e > worst_a.0 {
            worst_a = (e, name.to_string());
        }
    }
    eprintln!("after {STEPS} steps: max abs error {:.2e} ({})", worst_a.0, worst_a.1);
}

const TOL: Tol = Tol { loss: 2e-5, grad: 5e-5, zero_grad: 1e-4, forward: 1e-5, after: 5e-5 };

#[test]
fn golden_names_and_shapes_are_our_parameters() {
    // No device needed: the declared ParamSet against the file's weights.
    for path in [MAIN, VARIANT, NOAPP] {
        let g = Golden::read(path);
        let mut ps = ParamSet::new();
        NvsModel::new(&mut ps, &g.cfg, 1 << 27).unwrap();
        let decl: Vec<_> = ps.params.iter().chain(&ps.buffers).collect();
        let file: Vec<_> = g.st.tensors.keys().filter_map(|k| k.strip_prefix("weights.")).collect();
        assert_eq!(decl.len(), file.len(), "{path}: declared {} vs file {}", decl.len(), file.len());
        for d in decl {
            let (shape, _) = &g
                .st
                .tensors
                .get(&format!("weights.{}", d.name))
                .unwrap_or_else(|| panic!("{path}: no weights.{}", d.name));
            assert_eq!(&d.shape, shape, "{path}: {}", d.name);
        }
        for p in &ps.params {
            assert_eq!(&d_shape(&g, &format!("grad.{}", p.name)), &p.shape, "{path}: grad.{}", p.name);
        }
    }
}

fn d_shape(g: &Golden, name: &str) -> Vec<usize> {
    g.st.tensors.get(name).unwrap_or_else(|| panic!("golden lacks {name}")).0.clone()
}

#[test]
fn ten_steps_match_pytorch_tiny_l1_perceptual() {
    // Both kernel families (plain, and subgroup where the adapter has it).
    let g = Golden::read(MAIN);
    for (family, gpu) in gpus() {
        eprintln!("{family} kernels");
        let r = run_steps(gpu, &g);
        check(&g, &r, &TOL);
    }
}

#[test]
fn ten_steps_match_pytorch_variant_no3d_nobg_transposed_l2() {
    // Both kernel families (plain, and subgroup where the adapter has it).
    let g = Golden::read(VARIANT);
    for (family, gpu) in gpus() {
        eprintln!("{family} kernels");
        let r = run_steps(gpu, &g);
        check(&g, &r, &TOL);
    }
}

#[test]
fn ten_steps_match_pytorch_no_appearance_space() {
    // Both kernel families (plain, and subgroup where the adapter has it).
    let g = Golden::read(NOAPP);
    for (family, gpu) in gpus() {
        eprintln!("{family} kernels");
        let r = run_steps(gpu, &g);
        check(&g, &r, &TOL);
    }
}

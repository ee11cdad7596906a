//! The frozen ResNet-18 of the perceptual loss against PyTorch: a width-8
//! torchvision-layout network (tools/golden_resnet.py; weights in
//! tests/data/resnet_tiny.safetensors, golden maps / losses / input gradients
//! in tests/data/resnet_tiny_golden.safetensors), and the full width-64
//! network planned at 128 x 128, batch 16.

mod common;
use common::*;
use std::path::Path;

use geoaware::model::resnet::{perceptual_loss, PerceptualKind, ResNet18, ResNetStage};
use geoaware::nn::checkpoint::safetensors;
use geoaware::nn::{Ctx, ParamSet, Params};

/// The input formula of tools/golden_resnet.py.
fn image(b: usize, c: usize, h: usize, w: usize, phase: f64) -> f64 {
    let (b, c, h, w) = (b as f64, c as f64, h as f64, w as f64);
    (0.37 * b + 1.1 * c + 0.29 * h - 0.17 * w + phase).sin() + 0.3 * (0.05 * h * w + c + phase).cos()
}

fn make(phase: f64) -> Vec<f32> {
    let mut v = Vec::new();
    for b in 0..2 {
        for c in 0..3 {
            for h in 0..32 {
                for w in 0..32 {
                    v.push(image(b, c, h, w, phase) as f32);
                }
            }
        }
    }
    v
}

fn golden() -> safetensors::SafeTensors {
    safetensors::read(Path::new("tests/data/resnet_tiny_golden.safetensors")).unwrap()
}

fn want(g: &safetensors::SafeTensors, name: &str) -> Vec<f64> {
    g.tensors[name].1.iter().map(|&v| v as f64).collect()
}

/// Max-abs-scaled comparison: |got - want| <= rtol * max|want| (+ tiny atol).
fn close(what: &str, got: &[f32], want: &[f64], rtol: f64) {
    let scale = want.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    assert_close(what, got, want, rtol * scale + 1e-9, 0.0);
    let (gs, ws): (f64, f64) = (got.iter().map(|&v| v as f64).sum(), want.iter().sum());
    eprintln!("{what}: sum {gs:.6} vs torch {ws:.6}; max|torch| {scale:.3e}");
}

#[test]
fn tiny_resnet_matches_pytorch_features_losses_and_input_gradients() {
    let Some(gpu) = gpu() else { return };
    let g = golden();
    let x_data = make(0.0);
    let t_data = make(0.7);
    close("input formula", &x_data, &want(&g, "x"), 1e-6);
    close("target formula", &t_data, &want(&g, "target"), 1e-6);
    for kind in [PerceptualKind::CodeL1Three, PerceptualKind::PaperL2Layer2] {
        let mut ps = ParamSet::new();
        let net = ResNet18::new(&mut ps, "percep.", 8, ResNetStage::Layer2);
        let params = Params::allocate(gpu, ps, 1).unwrap();
        let report = net.load(gpu, Path::new("tests/data/resnet_tiny.safetensors"), &params).unwrap();
        assert!(report.missing.is_empty() && report.unused.is_empty(), "{report}");
        // Training mode on purpose: the frozen net must still use running statistics.
        let mut ctx = Ctx::new(gpu, &params, true);
        let x = gpu.tensor_from("x", &[2, 3, 32, 32], &x_data).unwrap();
        let t = gpu.tensor_from("target", &[2, 3, 32, 32], &t_data).unwrap();
        let fp = net.plan_features(&mut ctx, &x).unwrap();
        let ft = net.plan_features(&mut ctx, &t).unwrap();
        let (loss, grads) = perceptual_loss(&mut ctx, &fp, &ft, kind, 2.0).unwrap();
        let d_x = net.backward_features(&mut ctx, &fp, &grads).unwrap();
        assert_eq!(d_x.shape, vec![2, 3, 32, 32]);
        let mut plan = ctx.fwd;
        plan.extend(ctx.bwd);
        gpu.submit(&plan).unwrap();
        let rd = |t: &geoaware::gpu::Tensor| gpu.read(t).unwrap();
        if kind == PerceptualKind::CodeL1Three {
            close("relu1", &rd(&fp.relu1), &want(&g, "relu1"), 1e-4);
            close("layer1", &rd(fp.layer1.as_ref().unwrap()), &want(&g, "layer1"), 1e-4);
            close("layer2", &rd(fp.layer2.as_ref().unwrap()), &want(&g, "layer2"), 1e-4);
            close("loss_code", &rd(&loss), &want(&g, "loss_code"), 1e-4);
            close("d_x_code", &rd(&d_x), &want(&g, "d_x_code"), 1e-4);
        } else {
            close("loss_paper", &rd(&loss), &want(&g, "loss_paper"), 1e-4);
            close("d_x_paper", &rd(&d_x), &want(&g, "d_x_paper"), 1e-4);
        }
        // No parameter gradient is ever written (the grads arena stays zero).
        for c in &params.grads.chunks {
            assert!(rd(c).iter().all(|&v| v == 0.0), "a frozen parameter gradient was written");
        }
    }
}

#[test]
fn torchvision_names_and_shapes_are_declared() {
    // The width-64 network declares exactly the names of the torchvision-layout
    // tiny file (less num_batches_tracked), each shape scaled by 64 / 8 on its
    // channel axes.
    let mut ps = ParamSet::new();
    let _ = ResNet18::new(&mut ps, "", 64, ResNetStage::Layer2);
    let tiny = safetensors::read(Path::new("tests/data/resnet_tiny.safetensors")).unwrap();
    let decl: Vec<_> = ps.params.iter().chain(&ps.buffers).collect();
    assert_eq!(decl.len(), tiny.tensors.len(), "declared vs file tensor count");
    for d in &decl {
        let (shape, _) = tiny.tensors.get(&d.name).unwrap_or_else(|| panic!("{} not in the torchvision file", d.name));
        let scaled: Vec<usize> = shape.iter().map(|&s| if s == 3 || s == 7 || s == 1 { s } else { s * 8 }).collect();
        assert_eq!(d.shape, scaled, "{}", d.name);
    }
    let n_params: usize = ps.params.iter().map(|d| d.shape.iter().product::<usize>()).sum();
    // torchvision resnet18: conv1 9408 + bn1 128 + layer1 147968 + layer2 525568.
    assert_eq!(n_params, 9408 + 128 + 147_968 + 525_568);
}

#[test]
fn full_width_resnet_plans_at_128_batch_16() {
    let Some(gpu) = gpu() else { return };
    let mut ps = ParamSet::new();
    let net = ResNet18::new(&mut ps, "percep.", 64, ResNetStage::Layer2);
    let params = Params::allocate(gpu, ps, 1).unwrap();
    let mut ctx = Ctx::new(gpu, &params, false);
    let x = ctx.act("x", &[16, 3, 128, 128]).unwrap();
    let t = ctx.act("t", &[16, 3, 128, 128]).unwrap();
    let fp = net.plan_features(&mut ctx, &x).unwrap();
    let ft = net.plan_features(&mut ctx, &t).unwrap();
    assert_eq!(fp.relu1.shape, vec![16, 64, 64, 64]);
    assert_eq!(fp.layer1.as_ref().unwrap().shape, vec![16, 64, 32, 32]);
    assert_eq!(fp.layer2.as_ref().unwrap().shape, vec![16, 128, 16, 16]);
    let (_, grads) = perceptual_loss(&mut ctx, &fp, &ft, PerceptualKind::CodeL1Three, 2.0).unwrap();
    let d_x = net.backward_features(&mut ctx, &fp, &grads).unwrap();
    assert_eq!(d_x.shape, vec![16, 3, 128, 128]);
    eprintln!(
        "width-64 ResNet-18 at 16x3x128x128: {:.1} MiB of activations planned",
        ctx.allocated_bytes as f64 / 1048576.0
    );
}

#[test]
fn wrong_input_and_missing_weights_are_errors() {
    let Some(gpu) = gpu() else { return };
    let mut ps = ParamSet::new();
    let net = ResNet18::new(&mut ps, "", 16, ResNetStage::Layer2);
    let params = Params::allocate(gpu, ps, 1).unwrap();
    let mut ctx = Ctx::new(gpu, &params, false);
    let x = ctx.act("x", &[1, 4, 32, 32]).unwrap();
    assert!(net.plan_features(&mut ctx, &x).is_err());
    // The width-8 file does not fit a width-16 network: a shape error naming both.
    let e = net.load(gpu, Path::new("tests/data/resnet_tiny.safetensors"), &params).unwrap_err().to_string();
    assert!(e.contains("conv1.weight"), "{e}");
    // Paper loss needs layer2.
    let mut ps = ParamSet::new();
    let short = ResNet18::new(&mut ps, "", 8, ResNetStage::Layer1);
    let params = Params::allocate(gpu, ps, 1).unwrap();
    let mut ctx = Ctx::new(gpu, &params, false);
    let x = ctx.act("x", &[1, 3, 32, 32]).unwrap();
    let f = short.plan_features(&mut ctx, &x).unwrap();
    assert!(perceptual_loss(&mut ctx, &f, &f, PerceptualKind::PaperL2Layer2, 2.0).is_err());
}

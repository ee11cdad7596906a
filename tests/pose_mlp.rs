//! The pose regressor F (src/model/pose_mlp.rs) in inference mode against a
//! CPU reference, for both orders of ReLU and batch norm, and the
//! architecture string that keeps older checkpoints loadable.

mod common;
use common::*;

use geoaware::model::pose_mlp::{pose_mlp, BnPosition, PoseMlpConfig};
use geoaware::nn::{BufferId, Ctx, Layer, ParamSet, Params};
use geoaware::rng::Rng;

/// `[b, inp] -> [b, out]`: Linear (weight `[out, inp]`).
fn linear(x: &[f32], w: &[f32], bias: &[f32], b: usize, inp: usize) -> Vec<f32> {
    let out = bias.len();
    (0..b * out)
        .map(|k| {
            let (r, o) = (k / out, k % out);
            bias[o] + (0..inp).map(|i| x[r * inp + i] * w[o * inp + i]).sum::<f32>()
        })
        .collect()
}

#[test]
fn inference_matches_a_cpu_reference_in_both_orders() {
    let Some(gpu) = gpu() else { return };
    let (inp, hidden, out, b) = (5, 6, 4, 3);
    for bn in [BnPosition::BeforeRelu, BnPosition::AfterRelu] {
        let cfg = PoseMlpConfig { hidden, layers: 2, dropout: 0.5, bn };
        let mut ps = ParamSet::new();
        let mut mlp = pose_mlp(&mut ps, &cfg, inp, out);
        let params = Params::allocate(gpu, ps, 7).unwrap();
        let mut rng = Rng::new(11);
        // Non-trivial batch-norm parameters and running statistics.
        for (k, d) in params.set.params.iter().enumerate() {
            if d.name.starts_with("bn") {
                let v = rng.vec_f32(hidden, 0.5, 1.5);
                params.set_value(gpu, geoaware::nn::ParamId(k), &v).unwrap();
            }
        }
        for (k, d) in params.set.buffers.iter().enumerate() {
            let (lo, hi) = if d.name.ends_with("running_var") { (0.2, 2.0) } else { (-0.3, 0.3) };
            gpu.write(params.buffer(BufferId(k)), &rng.vec_f32(hidden, lo, hi)).unwrap();
        }
        let value = |name: &str| {
            let k = params.set.params.iter().position(|d| d.name == name).unwrap();
            gpu.read(params.value(geoaware::nn::ParamId(k))).unwrap()
        };
        let buffer = |name: &str| {
            let k = params.set.buffers.iter().position(|d| d.name == name).unwrap();
            gpu.read(params.buffer(BufferId(k))).unwrap()
        };
        let x = rng.vec_f32(b * inp, -2.0, 2.0);
        let input = gpu.tensor("x", &[b, inp]).unwrap();
        gpu.write(&input, &x).unwrap();
        let mut ctx = Ctx::new(gpu, &params, false);
        let y = mlp.forward(&mut ctx, &input).unwrap();
        gpu.run(&ctx.fwd).unwrap();
        let got = gpu.read(&y).unwrap();

        let mut h = x.clone();
        let mut c = inp;
        for l in 1..=2 {
            h = linear(&h, &value(&format!("fc{l}.weight")), &value(&format!("fc{l}.bias")), b, c);
            let (g, be) = (value(&format!("bn{l}.weight")), value(&format!("bn{l}.bias")));
            let (m, v) = (buffer(&format!("bn{l}.running_mean")), buffer(&format!("bn{l}.running_var")));
            let norm = |z: f32, j: usize| (z - m[j]) / (v[j] + 1e-5).sqrt() * g[j] + be[j];
            h = h
                .iter()
                .enumerate()
                .map(|(k, &z)| match bn {
                    BnPosition::BeforeRelu => norm(z, k % hidden).max(0.0),
                    BnPosition::AfterRelu => norm(z.max(0.0), k % hidden),
                })
                .collect();
            c = hidden;
        }
        let want = linear(&h, &value("out.weight"), &value("out.bias"), b, hidden);
        let err = got.iter().zip(&want).map(|(a, b)| (a - b).abs()).fold(0f32, f32::max);
        assert!(err < 1e-4, "{bn:?}: max |gpu - cpu| = {err}");
    }
}

#[test]
fn architecture_string_names_the_order_only_when_it_is_not_spec() {
    let spec = PoseMlpConfig { bn: BnPosition::AfterRelu, ..PoseMlpConfig::default() };
    assert_eq!(spec.architecture_json(), r#"{"hidden":2048,"layers":2,"dropout":0.5}"#);
    assert_eq!(PoseMlpConfig::default().bn, BnPosition::BeforeRelu);
    assert!(PoseMlpConfig::default().architecture_json().contains(r#""bn":"before_relu""#));
}

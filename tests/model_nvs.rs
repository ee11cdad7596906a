//! The novel-view-synthesis network (src/model/nvs.rs): planning for every
//! config switch, shapes, the appearance swap, the rotation, training on one
//! batch, and a finite-difference gradient check of the whole network.

mod common;
use common::*;
use geoaware::gpu::{Gpu, Plan};
use geoaware::model::nvs::{AppearanceMap, Background, NvsConfig, NvsInputs, NvsModel, NvsOutputs, Upsampling};
use geoaware::nn::autoencoder::smooth_images;
use geoaware::nn::{Ctx, ParamId, ParamSet, Params, TrainStep};
use geoaware::ops::{adam::AdamCfg, loss};

const B: usize = 4;

fn tiny() -> NvsConfig {
    NvsConfig { size: 32, feature_scale: 16, points: 8, appearance: 8, ..NvsConfig::default() }
}

fn rot_z(t: f64) -> [f32; 9] {
    let (c, s) = (t.cos() as f32, t.sin() as f32);
    [c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0]
}

fn rot_x(t: f64) -> [f32; 9] {
    let (c, s) = (t.cos() as f32, t.sin() as f32);
    [1.0, 0.0, 0.0, 0.0, c, -s, 0.0, s, c]
}

fn fill_inputs(gpu: &Gpu, inp: &NvsInputs, seed: u64) {
    let (b, s) = (inp.batch(), inp.images.shape[2]);
    gpu.write(&inp.images, &smooth_images(seed, b, 3, s)).unwrap();
    gpu.write(&inp.backgrounds, &smooth_images(seed + 1, b, 3, s)).unwrap();
    let r: Vec<f32> = (0..b).flat_map(|i| rot_z(0.3 + 0.7 * i as f64)).collect();
    gpu.write(&inp.rotations, &r).unwrap();
}

/// Runs the train-mode forward a few times so the batch-norm running
/// statistics approach the batch statistics (with the initial running mean 0 /
/// variance 1 the eval-mode signal of a fresh deep network nearly vanishes).
fn warm_batch_norm(gpu: &Gpu, cfg: &NvsConfig, limit: u64, params: &Params, inp: &NvsInputs) {
    let mut throwaway = ParamSet::new();
    let mut m = NvsModel::new(&mut throwaway, cfg, limit).unwrap();
    let mut ctx = Ctx::new(gpu, params, true);
    m.plan(&mut ctx, inp).unwrap();
    for _ in 0..40 {
        gpu.submit(&ctx.fwd).unwrap();
    }
    gpu.wait().unwrap();
}

fn id_of(params: &Params, name: &str) -> ParamId {
    ParamId(params.set.params.iter().position(|d| d.name == name).unwrap_or_else(|| panic!("no parameter {name}")))
}

/// Plans the forward (eval or train) and returns the output of one run.
fn forward_once(gpu: &Gpu, cfg: &NvsConfig, train: bool, seed: u64) -> (Vec<f32>, Vec<usize>) {
    let mut ps = ParamSet::new();
    let mut m = NvsModel::new(&mut ps, cfg, gpu.limits.max_storage_buffer_binding_size).unwrap();
    let params = Params::allocate(gpu, ps, 3).unwrap();
    let inp = NvsInputs::new(gpu, B, cfg.size).unwrap();
    fill_inputs(gpu, &inp, seed);
    let mut ctx = Ctx::new(gpu, &params, train);
    let out = m.plan(&mut ctx, &inp).unwrap();
    let d = ctx.act("d_out", &out.output.shape).unwrap();
    m.backward(&mut ctx, &d).unwrap();
    gpu.run(&ctx.fwd).unwrap();
    (gpu.read(&out.output).unwrap(), out.output.shape.clone())
}

#[test]
fn plans_every_switch_combination() {
    let Some(gpu) = gpu() else { return };
    for up in [Upsampling::Bilinear, Upsampling::BilinearThenTransposed] {
        for bg in [Background::Fused, Background::None] {
            for no3d in [false, true] {
                for appearance in [8, 0] {
                    for (bottleneck_norm, appearance_map) in
                        [(false, AppearanceMap::Tile), (true, AppearanceMap::Tile), (false, AppearanceMap::Linear)]
                    {
                        let cfg = NvsConfig {
                            upsampling: up,
                            background: bg,
                            no_3d_latent: no3d,
                            appearance,
                            bottleneck_norm,
                            appearance_map,
                            ..tiny()
                        };
                        let (y, shape) = forward_once(gpu, &cfg, true, 5);
                        assert_eq!(shape, vec![B, 3, 32, 32], "{cfg:?}");
                        assert!(y.iter().all(|v| v.is_finite()), "{cfg:?}");
                        assert!(y.iter().any(|v| *v != 0.0), "{cfg:?}: all zero");
                    }
                }
            }
        }
    }
}

#[test]
fn config_errors_name_the_field() {
    let mut ps = ParamSet::new();
    let bad = NvsConfig { appearance: 32, ..tiny() };
    let e = NvsModel::new(&mut ps, &bad, 1 << 27).err().expect("A = w3 must fail").to_string();
    assert!(e.contains("appearance") && e.contains("16"), "{e}");
    let e = NvsModel::new(&mut ps, &NvsConfig { size: 30, ..tiny() }, 1 << 27).err().unwrap().to_string();
    assert!(e.contains("size"), "{e}");
    let e = NvsModel::new(&mut ps, &NvsConfig { feature_scale: 3, ..tiny() }, 1 << 27).err().unwrap().to_string();
    assert!(e.contains("feature_scale"), "{e}");
    let e = toml::from_str::<NvsConfig>("sizee = 3").unwrap_err().to_string();
    assert!(e.contains("sizee"), "{e}");
    let c: NvsConfig = toml::from_str("upsampling = \"bilinear_then_transposed\"\nbackground = \"none\"").unwrap();
    assert_eq!((c.upsampling, c.background), (Upsampling::BilinearThenTransposed, Background::None));
}

/// An eval-mode model with its forward plan; `run` returns the output per sample.
struct Eval {
    inp: NvsInputs,
    out: NvsOutputs,
    fwd: Plan,
    _params: Params,
}

fn eval_model(gpu: &Gpu, cfg: &NvsConfig) -> Eval {
    let mut ps = ParamSet::new();
    let mut m = NvsModel::new(&mut ps, cfg, 1 << 27).unwrap();
    let params = Params::allocate(gpu, ps, 9).unwrap();
    let inp = NvsInputs::new(gpu, B, cfg.size).unwrap();
    fill_inputs(gpu, &inp, 21);
    warm_batch_norm(gpu, cfg, 1 << 27, &params, &inp);
    let (out, fwd) = {
        let mut ctx = Ctx::new(gpu, &params, false);
        let out = m.plan(&mut ctx, &inp).unwrap();
        (out, std::mem::take(&mut ctx.fwd))
    };
    Eval { inp, out, fwd, _params: params }
}

fn run_samples(gpu: &Gpu, e: &Eval) -> Vec<Vec<f32>> {
    gpu.run(&e.fwd).unwrap();
    let y = gpu.read(&e.out.output).unwrap();
    y.chunks(y.len() / B).map(|c| c.to_vec()).collect()
}

fn differs(a: &[f32], b: &[f32]) -> f32 {
    a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, f32::max)
}

#[test]
fn appearance_swap_uses_the_permuted_sample() {
    let Some(gpu) = gpu() else { return };
    let e = eval_model(gpu, &tiny());
    // Sample i uses the appearance of sample perm[i]: sample 1 borrows from 2.
    e.inp.write_perm(gpu, &[0, 2, 3, 1]).unwrap();
    let before = run_samples(gpu, &e);
    let mut img = gpu.read(&e.inp.images).unwrap();
    let per = img.len() / B;
    for v in &mut img[2 * per..3 * per] {
        *v = -*v;
    }
    gpu.write(&e.inp.images, &img).unwrap();
    let after = run_samples(gpu, &e);
    let d: Vec<f32> = (0..B).map(|i| differs(&before[i], &after[i])).collect();
    eprintln!("max |change| per sample after changing image 2: {d:?}");
    assert_eq!(d[0], 0.0, "sample 0 neither is nor borrows sample 2");
    assert_eq!(d[3], 0.0, "sample 3 borrows sample 1, not 2");
    assert!(d[1] > 1e-4, "sample 1 borrows sample 2's appearance but did not change");
    assert!(d[2] > 1e-4, "sample 2's own geometry changed");
    // The identity permutation: only sample 2 changes.
    e.inp.write_perm(gpu, &[0, 1, 2, 3]).unwrap();
    let a = run_samples(gpu, &e);
    assert!(differs(&a[1], &after[1]) > 1e-4, "perm change must change sample 1");
    assert!(e.inp.write_perm(gpu, &[0, 1, 2, 4]).unwrap_err().to_string().contains("perm[3]"));
}

#[test]
fn rotation_changes_the_output() {
    let Some(gpu) = gpu() else { return };
    for no3d in [false, true] {
        let e = eval_model(gpu, &NvsConfig { no_3d_latent: no3d, ..tiny() });
        let before = run_samples(gpu, &e);
        let mut r = gpu.read(&e.inp.rotations).unwrap();
        r[..9].copy_from_slice(&rot_x(1.1));
        gpu.write(&e.inp.rotations, &r).unwrap();
        let after = run_samples(gpu, &e);
        let d: Vec<f32> = (0..B).map(|i| differs(&before[i], &after[i])).collect();
        eprintln!("no_3d_latent={no3d}: change per sample after rotating sample 0: {d:?}");
        assert!(d[0] > 1e-4, "no_3d_latent={no3d}: R_ij of sample 0 changed but its output did not");
        assert!(d[1..].iter().all(|x| *x == 0.0), "other samples changed: {d:?}");
    }
}

#[test]
fn training_on_one_batch_lowers_the_loss_10x() {
    let Some(gpu) = gpu() else { return };
    // Dropout off: memorising one batch (with the 0.3 default the dropout
    // noise on the 24 latent coordinates keeps the loss near 0.07, a 3.4x fall).
    // 300 steps, past the knee of the curve: around step 150 the two kernel
    // families' rounding moves the loss by 20% (0.038 plain, 0.046 subgroup),
    // by step 300 both are 18-23x down and by step 400 both at 0.007.
    let cfg = NvsConfig { dropout: 0.0, ..tiny() };
    let lr = 3e-3;
    let mut ps = ParamSet::new();
    let mut m = NvsModel::new(&mut ps, &cfg, 1 << 27).unwrap();
    let params = Params::allocate(gpu, ps, 1).unwrap();
    let inp = NvsInputs::new(gpu, B, cfg.size).unwrap();
    fill_inputs(gpu, &inp, 31);
    inp.write_perm(gpu, &[1, 0, 3, 2]).unwrap();
    let target = gpu.tensor_from("target", &[B, 3, 32, 32], &smooth_images(77, B, 3, 32)).unwrap();
    let mut ctx = Ctx::new(gpu, &params, true);
    let out = m.plan(&mut ctx, &inp).unwrap();
    let loss_t = ctx.act("loss", &[1]).unwrap();
    let d_out = ctx.act("d_out", &out.output.shape).unwrap();
    let lp = loss::l2_loss(gpu, &out.output, &target, &loss_t, &d_out, 1.0).unwrap();
    m.backward(&mut ctx, &d_out).unwrap();
    let mut body = Plan::new();
    body.extend(std::mem::take(&mut ctx.fwd));
    body.add(lp);
    body.extend(std::mem::take(&mut ctx.bwd));
    let reseed = std::mem::take(&mut ctx.reseed);
    let mut step = TrainStep::new(gpu, &params, body, loss_t, reseed, AdamCfg { lr, ..AdamCfg::default() }).unwrap();
    let mut losses = Vec::new();
    for s in 0..300 {
        step.run(gpu).unwrap();
        if s % 25 == 0 || s == 299 {
            losses.push(step.read_loss(gpu).unwrap());
        }
    }
    eprintln!("nvs losses: {losses:?}");
    assert!(losses.iter().all(|l| l.is_finite()), "{losses:?}");
    let (first, last) = (losses[0], *losses.last().unwrap());
    assert!(last * 10.0 <= first, "loss fell only from {first} to {last}");
}

/// Whole-network gradient check in inference mode (dropout off, BN running
/// statistics), with the geometry head forced into 3 row blocks.
#[test]
fn gradients_match_finite_differences() {
    let Some(gpu) = gpu() else { return };
    let b = 2;
    for (cfg, names) in [
        (
            NvsConfig { size: 16, feature_scale: 16, points: 4, appearance: 4, ..NvsConfig::default() },
            vec![
                "encoder.1.conv1.weight",
                "geometry.weight.part1",
                "geometry.bias.part2",
                "appearance.weight",
                "decoder_fc.weight.part1",
                "decoder.2.conv1.weight",
                "background.conv1.weight",
                "fusion.conv1.weight",
                "fusion.conv2.bias",
                "output.weight",
            ],
        ),
        (
            NvsConfig {
                size: 16,
                feature_scale: 16,
                points: 4,
                appearance: 4,
                upsampling: Upsampling::BilinearThenTransposed,
                background: Background::None,
                no_3d_latent: true,
                appearance_relu: false,
                bottleneck_norm: true,
                ..NvsConfig::default()
            },
            vec![
                "geometry.weight.part0",
                "appearance.weight",
                "bottleneck.bn.weight",
                "bottleneck.bn.bias",
                "decoder_fc.weight.part3",
                "decoder.3.up.weight",
                "output.bias",
            ],
        ),
        (
            NvsConfig {
                size: 16,
                feature_scale: 16,
                points: 4,
                appearance: 4,
                appearance_map: AppearanceMap::Linear,
                ..NvsConfig::default()
            },
            vec!["appearance.weight", "appearance.bias", "appearance_fc.weight", "appearance_fc.bias"],
        ),
    ] {
        let mut ps = ParamSet::new();
        // geometry: in 32*2*2 = 128, out 12 -> limit of 5 rows -> parts 4, 4, 4.
        let mut m = NvsModel::new(&mut ps, &cfg, 128 * 4 * 5).unwrap();
        m.input_grad = true;
        let params = Params::allocate(gpu, ps, 4).unwrap();
        let inp = NvsInputs::new(gpu, b, cfg.size).unwrap();
        fill_inputs(gpu, &inp, 41);
        inp.write_perm(gpu, &[1, 1]).unwrap();
        warm_batch_norm(gpu, &cfg, 128 * 4 * 5, &params, &inp);
        let target = gpu.tensor("target", &[b, 3, 16, 16]).unwrap();
        let mut ctx = Ctx::new(gpu, &params, false);
        let out = m.plan(&mut ctx, &inp).unwrap();
        let loss_t = ctx.act("loss", &[1]).unwrap();
        let d_out = ctx.act("d_out", &out.output.shape).unwrap();
        let lp = loss::l2_loss(gpu, &out.output, &target, &loss_t, &d_out, 1e3).unwrap();
        let grads = m.backward(&mut ctx, &d_out).unwrap();
        let mut fwd = std::mem::take(&mut ctx.fwd);
        fwd.add(lp);
        let bwd = std::mem::take(&mut ctx.bwd);
        let mut full = Plan::new();
        for c in &params.grads.chunks {
            full.clear(c);
        }
        full.extend(fwd.clone());
        full.extend(bwd);
        // A target close to the output: a small loss with sizeable gradients
        // (the f32 loss is then resolved finely enough for the differences).
        gpu.run(&fwd).unwrap();
        let y0 = gpu.read(&out.output).unwrap();
        let offs = smooth_images(78, b, 3, 16);
        let t: Vec<f32> = y0.iter().zip(&offs).map(|(y, o)| y + 0.02 * o).collect();
        gpu.write(&target, &t).unwrap();
        gpu.run(&full).unwrap();
        // The loss of the GPU forward's output, summed on the host in f64 (the
        // f32 loss scalar is too coarse for differences of small gradients).
        let loss_at = |_: ()| -> f64 {
            gpu.run(&fwd).unwrap();
            let y = gpu.read(&out.output).unwrap();
            let n = y.len() as f64;
            1e3 * y.iter().zip(&t).map(|(a, b)| (*a as f64 - *b as f64).powi(2)).sum::<f64>() / n
        };
        let h = 3e-3f32;
        let mut checked = 0;
        let mut bad: Vec<String> = Vec::new();
        let mut rels: Vec<f64> = Vec::new();
        let mut check = |what: &str, t: &geoaware::gpu::Tensor, g: Vec<f32>| {
            let base = gpu.read(t).unwrap();
            let mut idx: Vec<usize> = (0..g.len()).collect();
            idx.sort_by(|&i, &j| g[j].abs().total_cmp(&g[i].abs()));
            for &i in idx.iter().take(3) {
                let mut v = base.clone();
                v[i] = base[i] + h;
                gpu.write(t, &v).unwrap();
                let lp = loss_at(());
                v[i] = base[i] - h;
                gpu.write(t, &v).unwrap();
                let lm = loss_at(());
                gpu.write(t, &base).unwrap();
                let fd = (lp - lm) / (2.0 * h as f64);
                let an = g[i] as f64;
                eprintln!("{what}[{i}]: backward {an:.6e} finite diff {fd:.6e}");
                if an.abs() < 1e-6 {
                    continue;
                }
                let rel = (an - fd).abs() / an.abs();
                rels.push(rel);
                if rel > 0.35 {
                    bad.push(format!("{what}[{i}]: backward {an} vs finite diff {fd}"));
                }
                checked += 1;
            }
        };
        for name in &names {
            let id = id_of(&params, name);
            let g = gpu.read(params.grad(id)).unwrap();
            check(name, params.value(id), g);
        }
        let gi = gpu.read(&grads.d_images).unwrap();
        check("d_images", &inp.images, gi);
        if let Some(db) = &grads.d_backgrounds {
            let g = gpu.read(db).unwrap();
            check("d_backgrounds", &inp.backgrounds, g);
        }
        assert!(bad.is_empty(), "{cfg:?}: {bad:#?}");
        rels.sort_by(f64::total_cmp);
        let median = rels[rels.len() / 2];
        eprintln!("relative errors: median {median:.3}, max {:.3}", rels[rels.len() - 1]);
        assert!(median < 5e-2, "median relative error {median} of {} entries", rels.len());
        assert!(checked >= 2 * (names.len() + 1), "only {checked} sizeable gradients checked");
    }
}

/// The paper config (S = 128, widths [64..512]) under lavapipe's 128 MiB
/// binding limit: the geometry head (65536 x 600) and the decoder Linear
/// (600 x 98304) are split into row blocks named `.part{k}`; no part exceeds
/// the limit and the row counts add up to PyTorch's shapes. (Host-only.)
#[test]
fn paper_config_splits_large_linears_into_named_row_blocks() {
    let cfg = NvsConfig { size: 128, feature_scale: 1, ..NvsConfig::default() };
    let limit = 128u64 << 20;
    let mut ps = ParamSet::new();
    NvsModel::new(&mut ps, &cfg, limit).unwrap();
    for (name, rows, cols) in [("geometry", 600, 512 * 16 * 16), ("decoder_fc", (512 - 128) * 16 * 16, 600)] {
        let parts: Vec<_> = ps.params.iter().filter(|d| d.name.starts_with(&format!("{name}.weight.part"))).collect();
        assert!(parts.len() >= 2, "{name}: expected a split, got {} parts", parts.len());
        for (k, d) in parts.iter().enumerate() {
            assert_eq!(d.name, format!("{name}.weight.part{k}"));
            assert_eq!(d.shape[1], cols);
            assert!((d.shape[0] * d.shape[1] * 4) as u64 <= limit, "{} {:?}", d.name, d.shape);
        }
        assert_eq!(parts.iter().map(|d| d.shape[0]).sum::<usize>(), rows, "{name}");
        let biases = ps.params.iter().filter(|d| d.name.starts_with(&format!("{name}.bias.part"))).count();
        assert_eq!(biases, parts.len());
    }
    let app: Vec<_> = ps.params.iter().filter(|d| d.name == "appearance.weight").collect();
    assert_eq!(app.len(), 1, "the appearance head fits and keeps PyTorch's name");
    assert_eq!(app[0].shape, vec![128, 512 * 16 * 16]);
}

/// The background joins the last up-block as in the authors' `unetUp`: that
/// block keeps only its conv-BN-ReLU, then conv3x3-ReLU (2 w0 -> w0) and
/// conv3x3-ReLU (w0 -> w0) without batch norm follow the concatenation.
#[test]
fn fusion_follows_the_authors_last_block() {
    let mut ps = ParamSet::new();
    NvsModel::new(&mut ps, &tiny(), 1 << 27).unwrap();
    let has = |n: &str| ps.params.iter().find(|d| d.name == n).map(|d| d.shape.clone());
    let w0 = 4; // 64 / feature_scale 16
    assert_eq!(has("fusion.conv1.weight"), Some(vec![w0, 2 * w0, 3, 3]));
    assert_eq!(has("fusion.conv2.weight"), Some(vec![w0, w0, 3, 3]));
    assert_eq!(has("decoder.3.conv1.weight"), Some(vec![w0, 2 * w0, 3, 3]));
    assert!(has("decoder.3.conv2.weight").is_none() && has("decoder.3.conv3.weight").is_none());
    assert!(has("decoder.2.conv3.weight").is_some(), "the upper blocks keep their two conv-ReLU");
    assert!(!ps.buffers.iter().any(|d| d.name.starts_with("fusion.")), "no batch norm after the fusion");
    // Without a background there is no fusion, and the last block is complete.
    let mut ps = ParamSet::new();
    NvsModel::new(&mut ps, &NvsConfig { background: Background::None, ..tiny() }, 1 << 27).unwrap();
    assert!(ps.params.iter().any(|d| d.name == "decoder.3.conv3.weight"));
    assert!(!ps.params.iter().any(|d| d.name.starts_with("fusion.")));
}

/// In training, every batch norm of the network takes its statistics from the
/// convolution before it where that kernel writes them (the subgroup 3x3
/// kernel; all 13 conv-BN pairs of the network at these sizes): no separate
/// statistics pass is planned. The plain family keeps the batch norm's own
/// pass, and inference plans neither.
#[test]
fn batch_norm_statistics_come_from_the_convolutions() {
    use geoaware::gpu::Step;
    for (family, gpu) in gpus() {
        for train in [true, false] {
            let cfg = tiny();
            let mut ps = ParamSet::new();
            let mut m = NvsModel::new(&mut ps, &cfg, gpu.limits.max_storage_buffer_binding_size).unwrap();
            let params = Params::allocate(gpu, ps, 3).unwrap();
            let inp = NvsInputs::new(gpu, B, cfg.size).unwrap();
            let mut ctx = Ctx::new(gpu, &params, train);
            m.plan(&mut ctx, &inp).unwrap();
            let count = |entry: &str| {
                ctx.fwd.steps.iter().filter(|s| matches!(s, Step::Kernel(k) if k.label.starts_with(entry))).count()
            };
            let (own, from_conv) = (count("bn_partial_stats("), count("bn_finalize_parts("));
            let want = match (train, family) {
                (false, _) => (0, 0),
                (true, "subgroup") => (0, 13),
                (true, _) => (13, 0),
            };
            assert_eq!((own, from_conv), want, "{family} train {train}");
        }
    }
}

#[test]
fn the_encoder_alone_gives_the_points_of_the_whole_forward() {
    use geoaware::model::forward::{HostBatch, NvsEval, NvsPointsEval};
    let Some(gpu) = gpu() else { return };
    for cfg in [tiny(), NvsConfig { appearance: 0, background: Background::None, ..tiny() }] {
        let mut ps = ParamSet::new();
        NvsModel::new(&mut ps, &cfg, 1 << 27).unwrap();
        let params = Params::allocate(gpu, ps, 5).unwrap();
        let inp = NvsInputs::new(gpu, B, cfg.size).unwrap();
        fill_inputs(gpu, &inp, 31);
        // Trained-like running statistics, so that the eval-mode points are not near zero.
        warm_batch_norm(gpu, &cfg, 1 << 27, &params, &inp);
        let images = smooth_images(41, B, 3, cfg.size);
        let whole = NvsEval::new(gpu, &cfg, &params, B).unwrap();
        whole.run(gpu, &HostBatch::unrotated(images.clone(), smooth_images(42, B, 3, cfg.size), B)).unwrap();
        let want = gpu.read(&whole.points).unwrap();
        let enc = NvsPointsEval::new(gpu, &cfg, &params, B).unwrap();
        assert_eq!(enc.batch(), B);
        let got = enc.run(gpu, &images).unwrap();
        assert_eq!(got.len(), B * cfg.points * 3);
        assert!(want.iter().any(|v| v.abs() > 1e-3), "the points are all near zero");
        assert_eq!(got, want, "points of the encoder alone differ from the whole forward's");
        // Another config's parameters are refused.
        let other = NvsConfig { points: cfg.points + 1, ..cfg.clone() };
        assert!(NvsPointsEval::new(gpu, &other, &params, B).is_err());
    }
}

//! Checkpoints: the safetensors container (round trip, other dtypes, broken
//! files), checkpoint save / load of a trained autoencoder (bit-exact resume),
//! weights-only checkpoints, architecture mismatches, atomic replacement and
//! foreign weights.

mod common;
use common::*;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use geoaware::nn::autoencoder::{smooth_images, Autoencoder, AutoencoderCfg};
use geoaware::nn::checkpoint::{
    load_checkpoint, load_weights, safetensors, save_checkpoint, save_weights, CheckpointError, TrainState,
};

/// A fresh, empty directory for one test.
fn tmpdir(name: &str) -> PathBuf {
    let d = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("checkpoint_{name}"));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Builds a safetensors file by hand: header JSON (unpadded) + data.
fn raw_file(header: &str, data: &[u8]) -> Vec<u8> {
    let mut b = (header.len() as u64).to_le_bytes().to_vec();
    b.extend_from_slice(header.as_bytes());
    b.extend_from_slice(data);
    b
}

#[test]
fn safetensors_round_trip_bytes_and_values() {
    let dir = tmpdir("round_trip");
    let p = dir.join("t.safetensors");
    let a: Vec<f32> = (0..24).map(|i| i as f32 * 0.5 - 3.0).collect();
    let b = vec![f32::MIN_POSITIVE, -0.0, 1e30, f32::EPSILON];
    let s = vec![42.0f32];
    let tensors: Vec<(&str, &[usize], &[f32])> =
        vec![("conv.weight", &[2, 3, 2, 2], &a), ("bn.bias", &[4], &b), ("scalar", &[], &s), ("empty", &[0, 3], &[])];
    let meta: BTreeMap<String, String> = [("k".to_string(), "v \"quoted\"".to_string())].into();
    safetensors::write(&p, &tensors, &meta).unwrap();

    let bytes = std::fs::read(&p).unwrap();
    let n = u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize;
    assert_eq!(n % 8, 0, "header length {n} is not padded to 8");
    assert_eq!(bytes.len(), 8 + n + 4 * (24 + 4 + 1), "file size");
    let header: serde_json::Value = serde_json::from_str(std::str::from_utf8(&bytes[8..8 + n]).unwrap()).unwrap();
    assert_eq!(header["conv.weight"]["dtype"], "F32");
    assert_eq!(header["conv.weight"]["shape"], serde_json::json!([2, 3, 2, 2]));
    assert_eq!(header["conv.weight"]["data_offsets"], serde_json::json!([0, 96]));
    assert_eq!(header["bn.bias"]["data_offsets"], serde_json::json!([96, 112]));
    assert_eq!(header["__metadata__"]["k"], "v \"quoted\"");
    // Raw data: little-endian f32 in the order given.
    assert_eq!(&bytes[8 + n..8 + n + 4], &(-3.0f32).to_le_bytes());

    let st = safetensors::read(&p).unwrap();
    assert_eq!(st.metadata, meta);
    assert_eq!(st.tensors.len(), 4);
    for (name, shape, data) in &tensors {
        let (s, d) = &st.tensors[*name];
        assert_eq!(s.as_slice(), *shape, "{name} shape");
        let bits: Vec<u32> = d.iter().map(|x| x.to_bits()).collect();
        let want: Vec<u32> = data.iter().map(|x| x.to_bits()).collect();
        assert_eq!(bits, want, "{name} values");
    }
    // Same input, same bytes.
    assert_eq!(safetensors::to_bytes(&p, &tensors, &meta).unwrap(), bytes);
}

#[test]
fn safetensors_reads_f16_bf16_f64_i64() {
    let f16: [u16; 5] = [0x3c00, 0xc000, 0x3555, 0x0001, 0x7bff]; // 1, -2, ~0.33325, 2^-24, 65504
    let bf16: [u16; 2] = [0x3f80, 0xc0a0]; // 1, -5
    let f64s = [0.1f64, -1e10];
    let i64s = [7i64, -3];
    let mut data = Vec::new();
    f16.iter().for_each(|h| data.extend_from_slice(&h.to_le_bytes()));
    bf16.iter().for_each(|h| data.extend_from_slice(&h.to_le_bytes()));
    f64s.iter().for_each(|v| data.extend_from_slice(&v.to_le_bytes()));
    i64s.iter().for_each(|v| data.extend_from_slice(&v.to_le_bytes()));
    let header = r#"{"h":{"dtype":"F16","shape":[5],"data_offsets":[0,10]},
        "b":{"dtype":"BF16","shape":[2],"data_offsets":[10,14]},
        "d":{"dtype":"F64","shape":[2,1],"data_offsets":[14,30]},
        "n":{"dtype":"I64","shape":[2],"data_offsets":[30,46]}}"#;
    let st = safetensors::parse(Path::new("hand.safetensors"), &raw_file(header, &data)).unwrap();
    assert_eq!(st.tensors["h"].1, vec![1.0, -2.0, 0.33325195, 5.9604645e-8, 65504.0]);
    assert_eq!(st.tensors["b"].1, vec![1.0, -5.0]);
    assert_eq!(st.tensors["d"], (vec![2, 1], vec![0.1f32, -1e10]));
    assert_eq!(st.tensors["n"].1, vec![7.0, -3.0]);
}

#[test]
fn safetensors_rejects_broken_files_naming_file_and_tensor() {
    let dir = tmpdir("broken");
    let ok = r#"{"w":{"dtype":"F32","shape":[2],"data_offsets":[0,8]}}"#;
    let cases: Vec<(&str, Vec<u8>, &[&str])> = vec![
        ("short", vec![1, 2, 3], &["shorter than the 8-byte header length"]),
        (
            "long_header",
            {
                let mut b = raw_file(ok, &[0; 8]);
                b[..8].copy_from_slice(&1000u64.to_le_bytes());
                b
            },
            &["header length 1000 exceeds"],
        ),
        ("not_json", raw_file("{\"w\": [", &[]), &["header is not JSON"]),
        ("not_object", raw_file("[1, 2]", &[]), &["header is not a JSON object"]),
        (
            "out_of_range",
            raw_file(r#"{"w":{"dtype":"F32","shape":[4],"data_offsets":[0,16]}}"#, &[0; 8]),
            &["tensor 'w'", "out of range", "8 bytes"],
        ),
        (
            "reversed",
            raw_file(r#"{"w":{"dtype":"F32","shape":[0],"data_offsets":[8,0]}}"#, &[0; 8]),
            &["tensor 'w'", "out of range"],
        ),
        (
            "overlap",
            raw_file(
                r#"{"a":{"dtype":"F32","shape":[2],"data_offsets":[0,8]},"b":{"dtype":"F32","shape":[2],"data_offsets":[4,12]}}"#,
                &[0; 12],
            ),
            &["tensor 'b'", "overlap tensor 'a'"],
        ),
        (
            "dtype",
            raw_file(r#"{"mask":{"dtype":"BOOL","shape":[8],"data_offsets":[0,8]}}"#, &[0; 8]),
            &["tensor 'mask'", "dtype BOOL is not supported"],
        ),
        (
            "size",
            raw_file(r#"{"w":{"dtype":"F32","shape":[3],"data_offsets":[0,8]}}"#, &[0; 8]),
            &["tensor 'w'", "shape [3] of F32 needs 12 bytes", "hold 8"],
        ),
        ("no_dtype", raw_file(r#"{"w":{"shape":[2],"data_offsets":[0,8]}}"#, &[0; 8]), &["tensor 'w'", "dtype"]),
        (
            "bad_shape",
            raw_file(r#"{"w":{"dtype":"F32","shape":[-2],"data_offsets":[0,8]}}"#, &[0; 8]),
            &["tensor 'w'", "'shape'"],
        ),
        ("bad_meta", raw_file(r#"{"__metadata__":{"step":3}}"#, &[]), &["__metadata__ value of 'step'"]),
    ];
    for (name, bytes, needles) in cases {
        let p = dir.join(format!("{name}.safetensors"));
        std::fs::write(&p, &bytes).unwrap();
        let e = safetensors::read(&p).expect_err(name).to_string();
        assert!(e.contains(&p.display().to_string()), "{name}: error does not name the file: {e}");
        for n in needles {
            assert!(e.contains(n), "{name}: error lacks '{n}': {e}");
        }
    }
    // The control: the valid header reads.
    safetensors::parse(Path::new("ok"), &raw_file(ok, &[0; 8])).unwrap();
    let e = safetensors::read(&dir.join("absent.safetensors")).unwrap_err().to_string();
    assert!(e.contains("absent.safetensors"), "{e}");
}

#[test]
fn writes_replace_the_file_by_rename_and_a_failed_write_keeps_the_old_one() {
    let dir = tmpdir("atomic");
    let meta = BTreeMap::new();
    // An interrupted write: the temporary file cannot be made (its name,
    // longer than the file's, is past the file system's 255 bytes); the old
    // checkpoint must stay intact and readable, and the error names the file.
    let long = dir.join(format!("{}.safetensors", "c".repeat(238)));
    let bytes = std::fs::read({
        let p = dir.join("first.safetensors");
        safetensors::write(&p, &[("x", &[2], &[1.0, 2.0])], &meta).unwrap();
        p
    })
    .unwrap();
    std::fs::write(&long, &bytes).unwrap();
    let e = safetensors::write(&long, &[("x", &[2], &[3.0, 4.0])], &meta).unwrap_err();
    assert!(e.to_string().contains(&long.display().to_string()), "{e}");
    assert!(!e.to_string().contains(".tmp"), "names the file, not the temporary one: {e}");
    assert_eq!(std::fs::read(&long).unwrap(), bytes, "a failed write changed the old file");
    assert_eq!(safetensors::read(&long).unwrap().tensors["x"].1, vec![1.0, 2.0]);
    std::fs::remove_file(&long).unwrap();
    let p = dir.join("ckpt.safetensors");
    std::fs::rename(dir.join("first.safetensors"), &p).unwrap();
    // A successful write replaces the file by rename (a new inode) and leaves no temp file.
    #[cfg(unix)]
    let ino = std::os::unix::fs::MetadataExt::ino(&std::fs::metadata(&p).unwrap());
    safetensors::write(&p, &[("x", &[2], &[3.0, 4.0])], &meta).unwrap();
    assert_eq!(safetensors::read(&p).unwrap().tensors["x"].1, vec![3.0, 4.0]);
    #[cfg(unix)]
    assert_ne!(ino, std::os::unix::fs::MetadataExt::ino(&std::fs::metadata(&p).unwrap()), "written in place");
    let names: Vec<String> =
        std::fs::read_dir(&dir).unwrap().map(|e| e.unwrap().file_name().to_string_lossy().into_owned()).collect();
    assert_eq!(names, vec!["ckpt.safetensors".to_string()], "temp files left behind");
}

fn arch(cfg: &AutoencoderCfg) -> String {
    format!("autoencoder width={} size={}", cfg.width, cfg.size)
}

/// Every arena entry (values, buffers, Adam moments) as bits.
fn snapshot(gpu: &geoaware::gpu::Gpu, ae: &Autoencoder) -> Vec<(String, Vec<u32>)> {
    [weights_snapshot(gpu, ae), moments_snapshot(gpu, ae)].concat()
}

/// The values and buffers of `ae` as bits.
fn weights_snapshot(gpu: &geoaware::gpu::Gpu, ae: &Autoencoder) -> Vec<(String, Vec<u32>)> {
    let p = &ae.params;
    bits(gpu, p.values.entries.iter().chain(&p.buffers.as_ref().unwrap().entries))
}

/// Adam's moments of `ae` as bits.
fn moments_snapshot(gpu: &geoaware::gpu::Gpu, ae: &Autoencoder) -> Vec<(String, Vec<u32>)> {
    bits(gpu, ae.params.adam_m.entries.iter().chain(&ae.params.adam_v.entries))
}

fn bits<'a>(gpu: &geoaware::gpu::Gpu, ts: impl Iterator<Item = &'a geoaware::gpu::Tensor>) -> Vec<(String, Vec<u32>)> {
    ts.map(|t| (t.name.clone(), gpu.read(t).unwrap().iter().map(|x| x.to_bits()).collect())).collect()
}

/// An autoencoder of `cfg` (seed 1) after three steps on smooth images.
fn trained_autoencoder(gpu: &geoaware::gpu::Gpu, cfg: AutoencoderCfg) -> (Autoencoder, Vec<f32>) {
    let imgs = smooth_images(5, cfg.batch, 3, cfg.size);
    let mut a = Autoencoder::new(gpu, cfg, 1).unwrap();
    gpu.write(&a.input, &imgs).unwrap();
    for _ in 0..3 {
        a.step.run(gpu).unwrap();
    }
    (a, imgs)
}

#[test]
fn checkpoint_restores_everything_bit_exactly_and_resumes_the_same_losses() {
    let Some(gpu) = gpu() else { return };
    let dir = tmpdir("resume");
    let path = dir.join("step3.safetensors");
    let cfg = AutoencoderCfg { width: 8, ..AutoencoderCfg::default() };
    let (mut a, imgs) = trained_autoencoder(gpu, cfg);
    let state = TrainState {
        step: a.step.step,
        rng_state: 0xDEAD_BEEF_0123_4567,
        architecture: arch(&cfg),
        extra: [("config".to_string(), "width = 8".to_string())].into(),
    };
    save_checkpoint(gpu, &path, &a.params, &state).unwrap();
    if let Ok(keep) = std::env::var("GEOAWARE_KEEP_CKPT") {
        std::fs::copy(&path, keep).unwrap();
    }
    let saved = snapshot(gpu, &a);

    // The file: PyTorch names and layouts, optimizer state, metadata.
    let st = safetensors::read(&path).unwrap();
    assert_eq!(st.tensors["enc1.weight"].0, vec![8, 3, 3, 3]);
    assert_eq!(st.tensors["up2.weight"].0, vec![8, 8, 2, 2]);
    assert_eq!(st.tensors["enc2_bn.running_var"].0, vec![16]);
    assert_eq!(st.tensors["optimizer.exp_avg_sq.out.bias"].0, vec![3]);
    assert_eq!(st.metadata["format"], "geoaware-checkpoint");
    assert_eq!(st.metadata["step"], "3");

    // A fresh model (another seed) loads it and matches bit for bit.
    let mut b = Autoencoder::new(gpu, cfg, 99).unwrap();
    gpu.write(&b.input, &imgs).unwrap();
    assert_ne!(snapshot(gpu, &b), saved, "the fresh model already equals the saved one");
    let got = load_checkpoint(gpu, &path, &b.params, &arch(&cfg)).unwrap();
    assert_eq!(got, state);
    assert_eq!(snapshot(gpu, &b), saved);

    // Resuming gives the same losses as continuing.
    b.step.step = got.step;
    let mut la = Vec::new();
    let mut lb = Vec::new();
    for _ in 0..2 {
        a.step.run(gpu).unwrap();
        la.push(a.step.read_loss(gpu).unwrap().to_bits());
        b.step.run(gpu).unwrap();
        lb.push(b.step.read_loss(gpu).unwrap().to_bits());
    }
    assert_eq!(la, lb, "resumed losses differ from the uninterrupted run");
}

#[test]
fn weights_only_checkpoint_holds_no_moments_and_loads_the_weights_exactly() {
    let Some(gpu) = gpu() else { return };
    let dir = tmpdir("weights_only");
    let (full, light) = (dir.join("full.safetensors"), dir.join("weights.safetensors"));
    let cfg = AutoencoderCfg { width: 8, ..AutoencoderCfg::default() };
    let (a, _) = trained_autoencoder(gpu, cfg);
    let state =
        TrainState { step: 3, rng_state: 7, architecture: arch(&cfg), extra: [("config".into(), "w".into())].into() };
    save_checkpoint(gpu, &full, &a.params, &state).unwrap();
    save_weights(gpu, &light, &a.params, &state).unwrap();

    // The file: every model tensor, no optimizer tensor, the flag; a third of the size.
    let (stf, stl) = (safetensors::read(&full).unwrap(), safetensors::read(&light).unwrap());
    let model: Vec<&String> = stf.tensors.keys().filter(|k| !k.starts_with("optimizer.")).collect();
    assert!(model.len() < stf.tensors.len());
    assert_eq!(stl.tensors.keys().collect::<Vec<_>>(), model);
    assert_eq!(stl.metadata["weights_only"], "true");
    assert!(!stf.metadata.contains_key("weights_only"));
    let size = |p: &Path| std::fs::metadata(p).unwrap().len() as f64;
    assert!(size(&light) < 0.4 * size(&full), "{} vs {}", size(&light), size(&full));

    // A fresh model loads the weights bit for bit and keeps its own moments.
    let b = Autoencoder::new(gpu, cfg, 99).unwrap();
    let before = moments_snapshot(gpu, &b);
    let got = load_checkpoint(gpu, &light, &b.params, &arch(&cfg)).unwrap();
    assert!(got.weights_only());
    assert_eq!((got.step, got.rng_state, got.extra["config"].as_str()), (3, 7, "w"));
    assert_eq!(weights_snapshot(gpu, &b), weights_snapshot(gpu, &a));
    assert_eq!(moments_snapshot(gpu, &b), before);
    assert!(!load_checkpoint(gpu, &full, &b.params, &arch(&cfg)).unwrap().weights_only());

    // Saving a full checkpoint from a weights-only state drops the flag.
    let again = dir.join("again.safetensors");
    save_checkpoint(gpu, &again, &b.params, &got).unwrap();
    assert!(!safetensors::read(&again).unwrap().metadata.contains_key("weights_only"));

    // Another architecture is refused as for a full checkpoint.
    let e = load_checkpoint(gpu, &light, &b.params, "autoencoder width=16 size=16").unwrap_err().to_string();
    assert!(e.contains("weights.safetensors") && e.contains("architecture"), "{e}");
}

#[test]
fn loading_into_another_architecture_names_the_mismatched_tensor() {
    let Some(gpu) = gpu() else { return };
    let dir = tmpdir("mismatch");
    let path = dir.join("w8.safetensors");
    let c8 = AutoencoderCfg { width: 8, ..AutoencoderCfg::default() };
    let a = Autoencoder::new(gpu, c8, 1).unwrap();
    let state = TrainState { architecture: arch(&c8), ..TrainState::default() };
    save_checkpoint(gpu, &path, &a.params, &state).unwrap();

    let c16 = AutoencoderCfg { width: 16, ..c8 };
    let b = Autoencoder::new(gpu, c16, 2).unwrap();
    let before = snapshot(gpu, &b);
    let e = load_checkpoint(gpu, &path, &b.params, &arch(&c16)).unwrap_err();
    assert!(matches!(e, CheckpointError::Mismatch { .. }), "{e:?}");
    let e = e.to_string();
    eprintln!("{e}");
    for needle in [
        "checkpoint ",
        "w8.safetensors does not fit this model",
        "has enc1.weight [8, 3, 3, 3], this model expects [16, 3, 3, 3]",
        "enc1_bn.weight [8], this model expects [16]",
        "more tensors of other shapes",
        "architecture 'autoencoder width=8 size=16', this model is 'autoencoder width=16 size=16'",
    ] {
        assert!(e.contains(needle), "error lacks '{needle}':\n{e}");
    }
    assert_eq!(snapshot(gpu, &b), before, "a failed load changed the model");

    // Same tensors, another architecture string: still refused.
    let a2 = Autoencoder::new(gpu, c8, 3).unwrap();
    let e = load_checkpoint(gpu, &path, &a2.params, "autoencoder v2").unwrap_err().to_string();
    assert!(e.contains("this model is 'autoencoder v2'"), "{e}");

    // A file with a tensor dropped and one added: both listed.
    let mut st = safetensors::read(&path).unwrap();
    st.tensors.remove("dec1.bias");
    st.tensors.insert("extra.weight".into(), (vec![1], vec![0.0]));
    let owned: Vec<(String, Vec<usize>, Vec<f32>)> = st.tensors.into_iter().map(|(n, (s, d))| (n, s, d)).collect();
    let tensors: Vec<(&str, &[usize], &[f32])> =
        owned.iter().map(|(n, s, d)| (n.as_str(), s.as_slice(), d.as_slice())).collect();
    let edited = dir.join("edited.safetensors");
    safetensors::write(&edited, &tensors, &st.metadata).unwrap();
    let e = load_checkpoint(gpu, &edited, &a2.params, &arch(&c8)).unwrap_err().to_string();
    assert!(e.contains("missing from the checkpoint: dec1.bias"), "{e}");
    assert!(e.contains("unexpected in the checkpoint (not in this model): extra.weight"), "{e}");

    // A foreign file is not a checkpoint.
    let foreign = dir.join("foreign.safetensors");
    safetensors::write(&foreign, &[("enc1.bias", &[8], &[0.0; 8])], &BTreeMap::new()).unwrap();
    let e = load_checkpoint(gpu, &foreign, &a2.params, &arch(&c8)).unwrap_err().to_string();
    assert!(e.contains("not a geoaware checkpoint") && e.contains("load_weights"), "{e}");
}

#[test]
fn load_weights_maps_prefixes_and_reports() {
    let Some(gpu) = gpu() else { return };
    let dir = tmpdir("weights");
    let path = dir.join("foreign.safetensors");
    let cfg = AutoencoderCfg { width: 8, ..AutoencoderCfg::default() };
    let ae = Autoencoder::new(gpu, cfg, 1).unwrap();
    let w: Vec<f32> = (0..8 * 3 * 9).map(|i| i as f32).collect();
    let rv: Vec<f32> = (0..8).map(|i| 1.0 + i as f32).collect();
    let tensors: Vec<(&str, &[usize], &[f32])> = vec![
        ("backbone.enc1.weight", &[8, 3, 3, 3], &w),
        ("backbone.enc1_bn.running_var", &[8], &rv),
        ("backbone.enc1_bn.num_batches_tracked", &[], &[10.0]),
        ("fc.weight", &[2, 2], &[0.0; 4]),
    ];
    safetensors::write(&path, &tensors, &BTreeMap::new()).unwrap();
    let r = load_weights(gpu, &path, &ae.params, &[("backbone.", "")]).unwrap();
    assert_eq!(r.loaded, vec!["enc1.weight".to_string(), "enc1_bn.running_var".to_string()]);
    assert!(r.missing.contains(&"enc1.bias".to_string()) && r.missing.contains(&"out.weight".to_string()));
    assert_eq!(r.unused, vec!["backbone.enc1_bn.num_batches_tracked".to_string(), "fc.weight".to_string()]);
    let name_of = |t: &geoaware::gpu::Tensor| t.name.clone();
    let enc1 = ae.params.values.entries.iter().find(|t| name_of(t) == "param.enc1.weight").unwrap();
    assert_eq!(gpu.read(enc1).unwrap(), w);
    let rvt = ae.params.buffers.as_ref().unwrap().entries.iter().find(|t| name_of(t) == "buffer.enc1_bn.running_var");
    assert_eq!(gpu.read(rvt.unwrap()).unwrap(), rv);
    eprintln!("{r}");

    // A shape mismatch is an error naming both shapes.
    let bad = dir.join("bad.safetensors");
    safetensors::write(&bad, &[("enc1.weight", &[4, 3, 3, 3], &[0.0; 108])], &BTreeMap::new()).unwrap();
    let e = load_weights(gpu, &bad, &ae.params, &[("", "")]).unwrap_err().to_string();
    assert!(e.contains("file has enc1.weight [4, 3, 3, 3], model tensor enc1.weight is [8, 3, 3, 3]"), "{e}");
}

#[test]
fn split_linear_layers_are_stored_joined_under_the_pytorch_name() {
    use geoaware::model::nvs::{NvsConfig, NvsModel};
    use geoaware::nn::{ParamSet, Params};
    let Some(gpu) = gpu() else { return };
    let dir = tmpdir("split");
    let cfg = NvsConfig { size: 32, feature_scale: 16, points: 16, appearance: 8, ..NvsConfig::default() };
    // A 20 KiB limit splits geometry (48 x 512 floats = 96 KiB) into row blocks.
    let mut ps = ParamSet::new();
    NvsModel::new(&mut ps, &cfg, 20 * 1024).unwrap();
    let names: Vec<&str> = ps.params.iter().map(|d| d.name.as_str()).collect();
    assert!(names.contains(&"geometry.weight.part0") && names.contains(&"geometry.weight.part4"), "{names:?}");
    let split = Params::allocate(gpu, ps, 7).unwrap();
    let state = TrainState { step: 3, rng_state: 1, architecture: "nvs".into(), extra: BTreeMap::new() };
    let path = dir.join("ckpt.safetensors");
    save_checkpoint(gpu, &path, &split, &state).unwrap();
    let st = safetensors::read(&path).unwrap();
    assert!(st.tensors.keys().all(|k| !k.contains(".part")), "no part names in the file");
    assert_eq!(st.tensors["geometry.weight"].0, vec![48, 512]);
    assert_eq!(st.tensors["geometry.bias"].0, vec![48]);
    assert_eq!(st.tensors["optimizer.exp_avg.geometry.weight"].0, vec![48, 512]);
    // Row order: the file's rows are part0's rows, then part1's, ...
    let mut joined = Vec::new();
    for (d, t) in split.set.params.iter().zip(&split.values.entries) {
        if d.name.starts_with("geometry.weight.part") {
            joined.extend(gpu.read(t).unwrap());
        }
    }
    assert_eq!(st.tensors["geometry.weight"].1, joined);
    // An unsplit model (the normal limit) loads the joined file, and back.
    let mut ps = ParamSet::new();
    NvsModel::new(&mut ps, &cfg, gpu.limits.max_storage_buffer_binding_size).unwrap();
    let whole = Params::allocate(gpu, ps, 8).unwrap();
    load_checkpoint(gpu, &path, &whole, "nvs").unwrap();
    let i = whole.set.params.iter().position(|d| d.name == "geometry.weight").unwrap();
    assert_eq!(gpu.read(&whole.values.entries[i]).unwrap(), joined);
    let path2 = dir.join("ckpt2.safetensors");
    save_checkpoint(gpu, &path2, &whole, &state).unwrap();
    let again = Params::allocate(gpu, split.set.clone(), 9).unwrap();
    load_checkpoint(gpu, &path2, &again, "nvs").unwrap();
    for (a, b) in split.values.entries.iter().zip(&again.values.entries) {
        assert_eq!(gpu.read(a).unwrap(), gpu.read(b).unwrap(), "{}", a.name);
    }
}

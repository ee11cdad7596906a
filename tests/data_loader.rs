//! The loader: virtual cameras (SPEC section 3), crop warps against the CPU
//! reference of `ops::warp`, projected joints against warped pixels, the
//! triplet sampler, label subsets, the test iterator, the cache and prefetch.

mod common;

use std::path::PathBuf;
use std::sync::Arc;

use geoaware::data::camera::{self, Camera, M3, V3};
use geoaware::data::crop::{self, Aug, CropConfig, CropGeom};
use geoaware::data::fixture::{self, FixtureSpec};
use geoaware::data::format::{self, DatasetInfo, SequenceJson, SubjectJson};
use geoaware::data::loader::{Dataset, GpuCropper, Loader, Prefetch, Sequence};
use geoaware::data::sampler::{self, Item, Sample, TripletSampler};
use geoaware::ops::warp::cpu;

fn cams(w: u32, h: u32) -> Vec<Camera> {
    let spec = FixtureSpec { width: w, height: h, ..FixtureSpec::default() };
    fixture::cameras(&spec).iter().map(|c| Camera::from_json(c).unwrap()).collect()
}

fn assert_m3(what: &str, a: &M3, b: &M3, tol: f64) {
    let e = camera::max_abs_diff(a, b);
    assert!(e <= tol, "{what}: {a:?} vs {b:?} (max diff {e:e})");
}

fn is_rotation(r: &M3) -> bool {
    camera::max_abs_diff(&camera::mat_mul(r, &camera::transpose(r)), &camera::IDENTITY) < 1e-12
        && (camera::det(r) - 1.0).abs() < 1e-12
}

#[test]
fn a_centred_crop_has_the_identity_virtual_camera() {
    let cam = &cams(256, 200)[0];
    let (cx, cy) = (cam.k[0][2], cam.k[1][2]);
    let g = CropGeom::at_pixel(cam, cx, cy, 0.4).unwrap();
    assert_m3("R_virt", &g.r_virt, &camera::IDENTITY, 1e-12);
    let v = g.view(cam, 64, Aug::NONE);
    assert_m3("crop rotation", &v.rot, &cam.r, 1e-12);
    // An off-centre crop is not the identity, and is a rotation whose z axis is
    // the centre's ray and whose x axis has no vertical component.
    let g = CropGeom::at_pixel(cam, cx + 70.0, cy - 40.0, 0.4).unwrap();
    assert!(is_rotation(&g.r_virt));
    assert!(camera::max_abs_diff(&g.r_virt, &camera::IDENTITY) > 0.05);
    let c = cam.ray(cx + 70.0, cy - 40.0);
    let z = camera::mat_vec(&g.r_virt, &[0.0, 0.0, 1.0]);
    for a in 0..3 {
        assert!((z[a] - c[a] / camera::norm(&c)).abs() < 1e-12);
    }
    assert!(g.r_virt[1][0].abs() < 1e-12, "the crop's x axis stays horizontal");
    assert!(g.r_virt[1][1] > 0.9, "the crop's y axis still points down");
    // The crop centre maps to the crop's middle pixel.
    let v = g.view(cam, 64, Aug { theta: 0.1, scale: 1.2 });
    let m = camera::mat_vec(&v.h, &[31.5, 31.5, 1.0]);
    assert!((m[0] / m[2] - cx - 70.0).abs() < 1e-9 && (m[1] / m[2] - cy + 40.0).abs() < 1e-9);
}

#[test]
fn relative_rotations_of_two_crops_map_their_poses() {
    let cs = cams(256, 256);
    let pose = fixture::pose_at(3, 0);
    let cam = &cs[0];
    let pts: Vec<V3> = pose.iter().map(|p| cam.to_cam(p)).collect();
    let g1 = CropGeom::around(&pts, 1.3).unwrap();
    // A second crop of the same frame and camera, centred elsewhere.
    let g2 = CropGeom::at_pixel(cam, 30.0, 200.0, 0.5).unwrap();
    let mut views =
        vec![g1.view(cam, 64, Aug { theta: 0.12, scale: 1.0 }), g2.view(cam, 64, Aug { theta: -0.15, scale: 1.1 })];
    // And crops of the same frame in the other cameras.
    for c in &cs[1..] {
        let pts: Vec<V3> = pose.iter().map(|p| c.to_cam(p)).collect();
        views.push(CropGeom::around(&pts, 1.3).unwrap().view(c, 64, Aug { theta: 0.05, scale: 1.0 }));
    }
    let cam_of = |i: usize| if i < 2 { &cs[0] } else { &cs[i - 1] };
    for i in 0..views.len() {
        for j in 0..views.len() {
            if i == j {
                continue;
            }
            let pi = views[i].pose(cam_of(i), &pose);
            let pj = views[j].pose(cam_of(j), &pose);
            let r_ij = camera::mat_mul(&views[j].rot, &camera::transpose(&views[i].rot));
            assert!(is_rotation(&views[i].rot));
            let mut moved = 0.0f64;
            for (a, b) in pi.iter().zip(&pj) {
                let m = camera::mat_vec(&r_ij, a);
                for k in 0..3 {
                    assert!((m[k] - b[k]).abs() < 1e-4, "crops {i} -> {j}: {m:?} vs {b:?}");
                }
                moved = moved.max(camera::norm(&camera::sub(a, b)));
            }
            assert!(moved > 10.0, "crops {i} and {j} should see the pose differently");
        }
    }
}

fn smooth_image(w: usize, h: usize) -> Vec<u8> {
    let mut px = vec![0u8; w * h * 3];
    for y in 0..h {
        for x in 0..w {
            for c in 0..3 {
                let v = 128.0 + 100.0 * ((x as f64 * 0.11 + c as f64).sin() * (y as f64 * 0.07 - c as f64).cos());
                px[(y * w + x) * 3 + c] = v as u8;
            }
        }
    }
    px
}

#[test]
fn crop_warps_match_the_cpu_reference() {
    let (w, h) = (97, 83);
    let src = smooth_image(w, h);
    let cam = Camera::from_json(
        &fixture::cameras(&FixtureSpec { width: w as u32, height: h as u32, ..Default::default() })[1],
    )
    .unwrap();
    let g = CropGeom::at_pixel(&cam, 20.0, 60.0, 0.3).unwrap();
    let v = g.view(&cam, 29, Aug { theta: 0.2, scale: 0.9 });
    let hom: Vec<f64> = v.h.iter().flatten().copied().collect();
    // Normalised warp vs the f64 reference on the normalised image (fill 0).
    let lut = crop::norm_lut();
    let mut chw = vec![0.0f32; 3 * w * h];
    crop::normalise_chw(&src, w, h, &mut chw);
    let want = cpu::warp_homography(&common::to64(&chw), &hom, 1, 3, h, w, 29, 29, 0.0);
    let mut got = vec![0.0f32; 3 * 29 * 29];
    crop::warp_normalised(&src, w, h, &v.h, 29, &lut, &mut got);
    common::assert_close("warp_normalised", &got, &want, 1e-5, 1e-5);
    assert!(got.iter().any(|&x| x == 0.0), "part of the crop lies outside the image");
    // RGB8 warp vs the reference (rounded).
    let hwc_to_chw =
        |p: &[u8]| -> Vec<f64> { (0..3).flat_map(|c| (0..p.len() / 3).map(move |i| p[i * 3 + c] as f64)).collect() };
    let want = cpu::warp_homography(&hwc_to_chw(&src), &hom, 1, 3, h, w, 29, 29, 7.0);
    let got = crop::warp_rgb8(&src, w, h, &v.h, 29, 29, [7, 7, 7]);
    common::assert_close("warp_rgb8", &common::to32(&hwc_to_chw(&got)), &want, 0.5 + 1e-3, 0.0);
}

fn temp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("geoaware-test-loader-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn small_spec() -> FixtureSpec {
    FixtureSpec { cameras: 3, frames: 4, width: 96, height: 80, ..FixtureSpec::default() }
}

#[test]
fn gpu_crops_match_the_cpu_crops() {
    let Some(gpu) = common::gpu() else { return };
    let dir = temp("gpu");
    fixture::write(&dir, &small_spec()).unwrap();
    let ds = Arc::new(Dataset::open(&dir).unwrap());
    let cfg = CropConfig { size: 24, scale_jitter: 0.1, ..CropConfig::default() };
    let loader = Loader::new(ds.clone(), cfg).unwrap();
    let mut s = TripletSampler::new(&ds, vec![0, 1], 8, 10.0, 0.1, 3).unwrap();
    let samples = s.next_batch();
    let cpu_b = loader.batch(&samples).unwrap();
    let gc = GpuCropper::new(gpu, 8, loader.p, 24).unwrap();
    let (meta, preps, homs) = loader.batch_meta(&samples).unwrap();
    gc.run(gpu, &preps, &homs).unwrap();
    let want: Vec<f64> = common::to64(&cpu_b.images);
    common::assert_close("GPU images", &gpu.read(&gc.images).unwrap(), &want, 1e-4, 1e-4);
    common::assert_close(
        "GPU backgrounds",
        &gpu.read(&gc.backgrounds).unwrap(),
        &common::to64(&cpu_b.backgrounds),
        1e-4,
        1e-4,
    );
    assert_eq!(meta.rotations, cpu_b.rotations);
    let _ = std::fs::remove_dir_all(dir);
}

/// Writes a frame that is black except for small Gaussian blobs (red channel)
/// at the projections of `joints`.
fn blob_frame(cam: &Camera, pose: &[V3; 17], joints: &[usize]) -> Vec<u8> {
    let (w, h) = (cam.width as usize, cam.height as usize);
    let mut px = vec![0u8; w * h * 3];
    for &j in joints {
        let uv = cam.project(&pose[j]).unwrap();
        for y in 0..h {
            for x in 0..w {
                let d2 = (x as f64 - uv[0]).powi(2) + (y as f64 - uv[1]).powi(2);
                let v = 255.0 * (-d2 / (2.0 * 1.2f64.powi(2))).exp();
                let o = (y * w + x) * 3;
                px[o] = px[o].max(v.round() as u8);
            }
        }
    }
    px
}

#[test]
fn projected_crop_joints_land_on_the_warped_image() {
    let dir = temp("blobs");
    let spec = FixtureSpec { cameras: 2, frames: 2, width: 240, height: 200, ..FixtureSpec::default() };
    fixture::write(&dir, &spec).unwrap();
    let ds0 = Dataset::open(&dir).unwrap();
    let joints = [3usize, 10, 13];
    let cam = ds0.sequences[0].cameras[1].clone();
    let pose = ds0.sequences[0].poses[1];
    let png = fixture::png_bytes(cam.width, cam.height, &blob_frame(&cam, &pose, &joints)).unwrap();
    std::fs::write(ds0.sequences[0].dir.join(format::frame_path(&cam.name, 1)), png).unwrap();
    let ds = Arc::new(Dataset::open(&dir).unwrap());
    let size = 96;
    let cfg = CropConfig { size, margin: 1.6, scale_jitter: 0.15, ..CropConfig::default() };
    let loader = Loader::new(ds, cfg).unwrap();
    for aug in [Aug::NONE, Aug { theta: 0.17, scale: 1.15 }, Aug { theta: -0.15, scale: 0.9 }] {
        let s = Sample { item: Item { seq: 0, cam: 1, frame: 1 }, aug };
        let b = loader.batch(&[s]).unwrap();
        let view = loader.view(&s).unwrap();
        let jc = view.joints_cam(&cam, &pose);
        // The batch's pose is the crop-camera joints minus the root.
        for j in 0..17 {
            for k in 0..3 {
                assert!((b.poses[3 * j + k] as f64 - (jc[j][k] - jc[0][k])).abs() < 1e-2);
            }
        }
        let red = |x: usize, y: usize| (b.images[y * size + x] * crop::STD[0] + crop::MEAN[0]) as f64;
        for &j in &joints {
            let uv = camera::project(&view.k_crop, &jc[j]).unwrap();
            let (cx, cy) = (uv[0].round() as i64, uv[1].round() as i64);
            let (mut sw, mut sx, mut sy) = (0.0, 0.0, 0.0);
            for y in cy - 5..=cy + 5 {
                for x in cx - 5..=cx + 5 {
                    assert!(x >= 0 && y >= 0 && (x as usize) < size && (y as usize) < size, "joint {j} off the crop");
                    let v = red(x as usize, y as usize);
                    sw += v;
                    sx += v * x as f64;
                    sy += v * y as f64;
                }
            }
            assert!(sw > 1.0, "no blob near joint {j} at {uv:?} ({aug:?})");
            let (mx, my) = (sx / sw, sy / sw);
            let e = ((mx - uv[0]).powi(2) + (my - uv[1]).powi(2)).sqrt();
            assert!(
                e < 0.3,
                "joint {j} ({aug:?}): blob at ({mx:.2}, {my:.2}), K_crop projects to {uv:?}, {e:.2} px apart"
            );
        }
    }
    let _ = std::fs::remove_dir_all(dir);
}

/// A dataset in memory (no files): sequences as (subject, frames, cameras).
fn mem_dataset(seqs: &[(&str, usize, usize)]) -> Dataset {
    let cs = cams(64, 64);
    let mut info = DatasetInfo {
        format: format::FORMAT_NAME.into(),
        version: 1,
        units: "mm".into(),
        subjects: Vec::new(),
        sequences: Vec::new(),
        actions: vec!["walk".into()],
        joints: format::JOINTS.iter().map(|s| s.to_string()).collect(),
        bones: format::BONES.to_vec(),
        source: String::new(),
    };
    let mut sequences = Vec::new();
    for (i, &(subj, frames, ncam)) in seqs.iter().enumerate() {
        if !info.subjects.iter().any(|s| s.name == subj) {
            info.subjects.push(SubjectJson { name: subj.into(), split: "train".into() });
        }
        let name = format!("seq{i}");
        info.sequences.push(SequenceJson {
            subject: subj.into(),
            name: name.clone(),
            action: "walk".into(),
            frames,
            fps: 50.0,
        });
        sequences.push(Sequence {
            subject: subj.into(),
            name,
            action: "walk".into(),
            split: "train".into(),
            dir: PathBuf::new(),
            frames,
            fps: 50.0,
            cameras: cs[..ncam].to_vec(),
            poses: (0..frames).map(|f| fixture::pose_at(f, 0)).collect(),
            boxes: None,
        });
    }
    Dataset { dir: PathBuf::new(), info, sequences }
}

#[test]
fn triplet_groups_have_the_structure() {
    let ds = mem_dataset(&[("S1", 5, 4), ("S5", 2, 2), ("S6", 1, 4), ("S7", 9, 1)]);
    assert!(TripletSampler::new(&ds, vec![0, 1], 6, 10.0, 0.0, 1).is_err(), "6 is not a multiple of 4");
    assert!(TripletSampler::new(&ds, vec![2, 3], 8, 10.0, 0.0, 1).is_err(), "no usable sequence");
    let mut s = TripletSampler::new(&ds, vec![0, 1, 2, 3], 16, 10.0, 0.0, 42).unwrap();
    let mut seen = std::collections::HashSet::new();
    let mut max_theta = 0.0f64;
    for _ in 0..200 {
        let b = s.next_batch();
        assert_eq!(b.len(), 16);
        for g in b.chunks(4) {
            let it: Vec<Item> = g.iter().map(|x| x.item).collect();
            assert!(it.iter().all(|i| i.seq == it[0].seq), "{it:?}");
            assert!(it[0].seq == 0 || it[0].seq == 1, "sequences 2 and 3 cannot make groups: {it:?}");
            assert_eq!(it[0].frame, it[1].frame);
            assert_eq!(it[2].frame, it[3].frame);
            assert_ne!(it[0].frame, it[2].frame);
            assert_ne!(it[0].cam, it[1].cam);
            assert_ne!(it[2].cam, it[3].cam);
            for x in &it {
                assert!(x.frame < ds.sequences[x.seq].frames && x.cam < ds.sequences[x.seq].cameras.len());
                seen.insert(*x);
            }
            for x in g {
                max_theta = max_theta.max(x.aug.theta.abs());
                assert_eq!(x.aug.scale, 1.0);
            }
        }
    }
    assert!(max_theta <= 10f64.to_radians() && max_theta > 9f64.to_radians(), "{max_theta}");
    assert_eq!(seen.len(), 5 * 4 + 2 * 2, "every (seq, cam, frame) of the usable sequences appears");
    // Seeded.
    let a: Vec<_> =
        (0..3).map(|_| TripletSampler::new(&ds, vec![0, 1], 8, 10.0, 0.1, 9).unwrap().next_batch()).collect();
    assert_eq!(a[0], a[1]);
    let c = TripletSampler::new(&ds, vec![0, 1], 8, 10.0, 0.1, 10).unwrap().next_batch();
    assert_ne!(a[0], c);
}

#[test]
fn label_subsets_are_deterministic_and_sized() {
    let ds = mem_dataset(&[("S1", 300, 2), ("S1", 200, 2), ("S5", 80, 2), ("S9", 50, 2)]);
    let all = sampler::label_subset(&ds, "S1,S5", 0).unwrap();
    assert_eq!(all.len(), 580);
    assert!(all.iter().all(|&(s, _)| s <= 2));
    let ten = sampler::label_subset(&ds, "S1:10%", 7).unwrap();
    assert_eq!(ten.len(), 50);
    assert!(ten.iter().all(|&(s, f)| s <= 1 && f < ds.sequences[s].frames));
    assert_eq!(ten, sampler::label_subset(&ds, "S1:10%", 7).unwrap(), "same seed, same subset");
    assert_ne!(ten, sampler::label_subset(&ds, "S1:10%", 8).unwrap(), "another seed, another subset");
    let one = sampler::label_subset(&ds, "S1:1%", 7).unwrap();
    assert_eq!(one.len(), 5);
    assert!(one.iter().all(|x| ten.contains(x)), "1% is inside 10%");
    assert_eq!(sampler::label_subset(&ds, "S1:0.1%", 7).unwrap().len(), 1, "at least one frame");
    // Adding a subject does not change another subject's frames.
    let mixed = sampler::label_subset(&ds, "S1:10%, S5:50%", 7).unwrap();
    assert_eq!(mixed.len(), 90);
    assert_eq!(mixed.iter().filter(|x| x.0 <= 1).copied().collect::<Vec<_>>(), ten);
    for bad in ["S1:10.5", "S1:0", "S1:0%", "S1:150%", "S1:x%", "S1:x", "S2", ""] {
        let e = sampler::label_subset(&ds, bad, 7).unwrap_err();
        assert!(!e.is_empty(), "{bad}");
    }
    // Counts of images (2 cameras a frame here): the fewest frames holding
    // them, nested with each other and with the percentages of one seed.
    let c100 = sampler::label_subset(&ds, "S1:100", 7).unwrap();
    assert_eq!(c100.len(), 50, "100 images = 50 frames of 2 cameras");
    assert_eq!(c100, ten, "S1:100 images is S1:10% of S1's 500 frames");
    assert_eq!(sampler::label_subset(&ds, "S1:11", 7).unwrap().len(), 6, "11 images need 6 frames");
    let c10 = sampler::label_subset(&ds, "S1:10", 7).unwrap();
    assert!(c10.len() == 5 && c10.iter().all(|x| c100.contains(x)), "smaller counts are subsets");
    assert_eq!(sampler::label_subset(&ds, "S1:1000", 7).unwrap().len(), 500, "every image");
    let e = sampler::label_subset(&ds, "S1:1001", 7).unwrap_err();
    assert!(e.contains("1000 labelled images") && e.contains("at most 1000"), "{e}");
    let e = sampler::label_subset(&ds, "S1:10.5", 7).unwrap_err();
    assert!(e.contains("count of images") && e.contains("percentage"), "{e}");
}

#[test]
fn the_test_iterator_is_deterministic() {
    let ds = mem_dataset(&[("S9", 7, 3), ("S11", 4, 2)]);
    let items: Vec<Item> = sampler::test_items(&ds, &[0, 1], 2).collect();
    assert_eq!(items.len(), 4 * 3 + 2 * 2);
    assert_eq!(items[0], Item { seq: 0, cam: 0, frame: 0 });
    assert_eq!(items[1], Item { seq: 0, cam: 1, frame: 0 });
    assert_eq!(items[3], Item { seq: 0, cam: 0, frame: 2 });
    assert_eq!(items[12], Item { seq: 1, cam: 0, frame: 0 });
    assert_eq!(*items.last().unwrap(), Item { seq: 1, cam: 1, frame: 2 });
    assert_eq!(items, sampler::test_items(&ds, &[0, 1], 2).collect::<Vec<_>>());
    assert_eq!(sampler::test_items(&ds, &[1], 1).count(), 8);
}

#[test]
fn the_cache_decodes_once_and_prefetch_repeats_the_batches() {
    let dir = temp("cache");
    fixture::write(&dir, &small_spec()).unwrap();
    let ds = Arc::new(Dataset::open(&dir).unwrap());
    let loader = Arc::new(Loader::new(ds.clone(), CropConfig { size: 16, ..CropConfig::default() }).unwrap());
    let it = Item { seq: 1, cam: 2, frame: 3 };
    let a = loader.prepared(it).unwrap();
    let b = loader.prepared(it).unwrap();
    assert!(Arc::ptr_eq(&a, &b));
    let st = loader.cache_stats();
    assert_eq!((st.misses, st.hits, st.entries), (1, 1, 1));
    assert_eq!(st.bytes, 6 * loader.p * loader.p);
    // Prefetched batches are the ones drawn directly with the same seed.
    let mut direct = TripletSampler::new(&ds, vec![0, 1], 8, 10.0, 0.0, 5).unwrap();
    let mut s2 = direct.clone();
    let pf = Prefetch::spawn(loader.clone(), move || s2.next_batch(), 2);
    for _ in 0..3 {
        let got = pf.next_batch().unwrap();
        let want = loader.batch(&direct.next_batch()).unwrap();
        assert_eq!(got.items, want.items);
        assert_eq!(got.images, want.images);
        assert_eq!(got.poses, want.poses);
        assert_eq!(got.images.len(), 8 * 3 * 16 * 16);
        assert_eq!(got.rotations.len(), 8 * 9);
    }
    drop(pf);
    // A tiny cache budget keeps nothing but still serves crops.
    let small = Loader::new(ds, CropConfig { size: 16, cache_mib: 0, ..CropConfig::default() }).unwrap();
    small.prepared(it).unwrap();
    assert_eq!(small.cache_stats().entries, 0);
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn boxes_give_crops_like_the_joints() {
    let dir = temp("boxes");
    fixture::write(&dir, &small_spec()).unwrap();
    let ds = Dataset::open(&dir).unwrap();
    let s = &ds.sequences[0];
    // boxes.json = the joints' projected bounding boxes.
    let mut boxes = format::BoxesJson::new();
    for c in &s.cameras {
        let list = s
            .poses
            .iter()
            .map(|p| {
                let uv: Vec<[f64; 2]> = p.iter().map(|q| c.project(q).unwrap()).collect();
                let f = |a: usize, lo: bool| {
                    uv.iter().map(|x| x[a]).fold(if lo { f64::MAX } else { f64::MIN }, |m, v| {
                        if lo {
                            m.min(v)
                        } else {
                            m.max(v)
                        }
                    })
                };
                [f(0, true), f(1, true), f(0, false), f(1, false)]
            })
            .collect();
        boxes.insert(c.name.clone(), list);
    }
    format::write_json(&s.dir.join("boxes.json"), &boxes).unwrap();
    let ds = Arc::new(Dataset::open(&dir).unwrap());
    assert!(ds.sequences[0].boxes.is_some());
    let by_box = Loader::new(ds.clone(), CropConfig::default()).unwrap();
    let by_joints = Loader::new(ds, CropConfig { use_boxes: false, ..CropConfig::default() }).unwrap();
    for cam in 0..3 {
        let it = Item { seq: 0, cam, frame: 2 };
        let (a, b) = (by_box.geometry(it).unwrap(), by_joints.geometry(it).unwrap());
        let za = camera::mat_vec(&a.r_virt, &[0.0, 0.0, 1.0]);
        let zb = camera::mat_vec(&b.r_virt, &[0.0, 0.0, 1.0]);
        assert!(camera::dot(&za, &zb) > (0.5f64).to_radians().cos(), "centres within half a degree");
        assert!((a.side / b.side - 1.0).abs() < 0.05, "sides {} vs {}", a.side, b.side);
    }
    let _ = std::fs::remove_dir_all(dir);
}

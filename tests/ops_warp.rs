//! Homography warp: GPU vs CPU on a perspective homography, and the
//! identity / integer translation / scale-by-2 cases exactly.

mod common;
use common::*;
use geoaware::gpu::{Gpu, Tensor};
use geoaware::ops::warp::{self, cpu};

fn up(gpu: &Gpu, name: &str, shape: &[usize], v: &[f64]) -> Tensor {
    gpu.tensor_from(name, shape, &to32(v)).unwrap()
}

fn gpu_warp(gpu: &Gpu, src: &[f64], hom: &[f64], s: [usize; 4], oh: usize, ow: usize, fill: f32) -> Vec<f32> {
    let [b, c, _, _] = s;
    let ts = up(gpu, "src", &s, src);
    let th = up(gpu, "h", &[b, 3, 3], hom);
    let td = gpu.tensor("dst", &[b, c, oh, ow]).unwrap();
    gpu.run_kernel(&warp::warp_homography(gpu, &ts, &th, &td, fill).unwrap()).unwrap();
    gpu.read(&td).unwrap()
}

const ID: [f64; 9] = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0];

#[test]
fn identity_reproduces_the_image() {
    let Some(gpu) = gpu() else { return };
    let s = [2, 3, 7, 9];
    let src = rand_vec(1, 2 * 3 * 7 * 9);
    let hom: Vec<f64> = ID.iter().chain(ID.iter()).copied().collect();
    assert_close("identity", &gpu_warp(gpu, &src, &hom, s, 7, 9, 5.0), &src, 0.0, 0.0);
    // A larger destination: the pixels beyond the source read the fill.
    let got = gpu_warp(gpu, &src, &hom, s, 8, 10, 5.0);
    let want = cpu::warp_homography(&src, &hom, 2, 3, 7, 9, 8, 10, 5.0);
    assert_close("identity, larger dst", &got, &want, 0.0, 0.0);
    assert_eq!(got[7 * 10 + 3], 5.0);
    assert_eq!(got[3 * 10 + 9], 5.0);
}

#[test]
fn integer_translation_shifts_the_image() {
    let Some(gpu) = gpu() else { return };
    let (h, w) = (6, 8);
    let src = rand_vec(2, h * w);
    // dst (x, y) reads src (x + 2, y - 1).
    let hom = [1.0, 0.0, 2.0, 0.0, 1.0, -1.0, 0.0, 0.0, 1.0];
    let got = gpu_warp(gpu, &src, &hom, [1, 1, h, w], h, w, -3.0);
    for y in 0..h {
        for x in 0..w {
            let (sx, sy) = (x as i64 + 2, y as i64 - 1);
            let want = if sx < w as i64 && sy >= 0 { src[sy as usize * w + sx as usize] as f32 } else { -3.0 };
            assert_eq!(got[y * w + x], want, "pixel ({x}, {y})");
        }
    }
}

#[test]
fn scale_by_two_picks_pixels() {
    let Some(gpu) = gpu() else { return };
    let (h, w) = (9, 11);
    let src = rand_vec(3, 2 * h * w);
    let hom = [2.0, 0.0, 0.0, 0.0, 2.0, 0.0, 0.0, 0.0, 1.0];
    let (oh, ow) = (5, 6);
    let got = gpu_warp(gpu, &src, &hom, [1, 2, h, w], oh, ow, 0.0);
    for c in 0..2 {
        for y in 0..oh {
            for x in 0..ow {
                assert_eq!(got[(c * oh + y) * ow + x], src[(c * h + 2 * y) * w + 2 * x] as f32, "c{c} ({x}, {y})");
            }
        }
    }
    // Half-pixel shift: the mean of two neighbours.
    let hom = [1.0, 0.0, 0.5, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0];
    let got = gpu_warp(gpu, &src, &hom, [1, 2, h, w], h, w, 0.0);
    assert!((got[3 * w + 4] as f64 - 0.5 * (src[3 * w + 4] + src[3 * w + 5])).abs() < 1e-6);
}

#[test]
fn perspective_homography_matches_cpu() {
    let Some(gpu) = gpu() else { return };
    let (b, c, h, w, oh, ow) = (3, 3, 13, 17, 11, 15);
    let src = rand_vec(4, b * c * h * w);
    // Crop-like homographies: x_src ~ K R K_crop^-1 x_crop, small rotations.
    let mut hom = Vec::new();
    for s in 0..b {
        let t = 0.05 * (s as f64 + 1.0);
        let m = [
            1.1 * t.cos(),
            -t.sin(),
            1.5 + s as f64,
            t.sin(),
            0.9 * t.cos(),
            -0.5,
            0.01 * s as f64,
            -0.02,
            1.0 + 0.1 * s as f64,
        ];
        hom.extend(m.iter().map(|&v| v as f32 as f64));
    }
    // Last sample: a map with w <= 0 for part of the image.
    let last = 9 * (b - 1);
    hom[last + 6] = -0.2;
    let got = gpu_warp(gpu, &src, &hom, [b, c, h, w], oh, ow, 0.25);
    let want = cpu::warp_homography(&src, &hom, b, c, h, w, oh, ow, 0.25);
    assert_close("perspective warp", &got, &want, 1e-4, 1e-4);
    assert!(got.iter().any(|&v| v == 0.25), "some pixels should read the fill");
}

#[test]
fn shape_mismatch_is_an_error_naming_the_tensor() {
    let Some(gpu) = gpu() else { return };
    let src = gpu.tensor("src", &[2, 3, 8, 8]).unwrap();
    let h_bad = gpu.tensor("h_bad", &[2, 9]).unwrap();
    let dst = gpu.tensor("dst", &[2, 3, 4, 4]).unwrap();
    let e = warp::warp_homography(gpu, &src, &h_bad, &dst, 0.0).unwrap_err().to_string();
    assert!(e.contains("h_bad"), "{e}");
    let h = gpu.tensor("h", &[2, 3, 3]).unwrap();
    let dst_bad = gpu.tensor("dst_bad", &[2, 4, 4, 4]).unwrap();
    let e = warp::warp_homography(gpu, &src, &h, &dst_bad, 0.0).unwrap_err().to_string();
    assert!(e.contains("dst_bad"), "{e}");
}

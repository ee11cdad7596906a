//! Image metrics of src/eval.rs: PSNR, SSIM and the person region against closed forms and a
//! direct (non-separable) SSIM.

use geoaware::data::crop::denormalise;
use geoaware::eval::{psnr, ssim, PSNR_CAP_DB};
use geoaware::rng::Rng;

fn rand_img(seed: u64, n: usize) -> Vec<f64> {
    let mut r = Rng::new(seed);
    (0..n).map(|_| r.uniform()).collect()
}

#[test]
fn psnr_matches_its_formula_and_caps_identical_images() {
    let a = vec![0.5; 300];
    let b: Vec<f64> = a.iter().map(|v| v + 0.1).collect();
    // mse = 0.01 -> 20 dB
    assert!((psnr(&a, &b) - 20.0).abs() < 1e-9);
    assert_eq!(psnr(&a, &a), PSNR_CAP_DB);
}

/// SSIM with the 11 x 11 Gaussian window computed directly (2-D sums).
fn ssim_direct(a: &[f64], b: &[f64], h: usize, w: usize) -> f64 {
    let g: Vec<f64> = (0..11).map(|i| (-((i as f64 - 5.0).powi(2)) / 4.5).exp()).collect();
    let s: f64 = g.iter().sum();
    let (c1, c2) = (1e-4, 9e-4);
    let mut total = 0.0;
    let mut n = 0;
    for y in 0..h - 10 {
        for x in 0..w - 10 {
            let (mut ma, mut mb, mut aa, mut bb, mut ab) = (0.0, 0.0, 0.0, 0.0, 0.0);
            for dy in 0..11 {
                for dx in 0..11 {
                    let k = g[dy] * g[dx] / (s * s);
                    let (p, q) = (a[(y + dy) * w + x + dx], b[(y + dy) * w + x + dx]);
                    ma += k * p;
                    mb += k * q;
                    aa += k * p * p;
                    bb += k * q * q;
                    ab += k * p * q;
                }
            }
            let (va, vb, cab) = (aa - ma * ma, bb - mb * mb, ab - ma * mb);
            total += (2.0 * ma * mb + c1) * (2.0 * cab + c2) / ((ma * ma + mb * mb + c1) * (va + vb + c2));
            n += 1;
        }
    }
    total / n as f64
}

#[test]
fn ssim_matches_the_direct_definition() {
    let (h, w) = (17, 23);
    let a = rand_img(1, h * w);
    let b: Vec<f64> = a.iter().zip(rand_img(2, h * w)).map(|(p, q)| 0.7 * p + 0.3 * q).collect();
    let fast = ssim(&a, &b, 1, h, w);
    let direct = ssim_direct(&a, &b, h, w);
    assert!((fast - direct).abs() < 1e-9, "{fast} vs {direct}");
    assert!(fast > 0.3 && fast < 0.99, "{fast}");
}

#[test]
fn ssim_closed_forms_and_properties() {
    let (h, w) = (16, 16);
    // Constant images a, b: SSIM = (2ab + C1) / (a^2 + b^2 + C1).
    let (x, y) = (0.2, 0.6);
    let s = ssim(&vec![x; 3 * h * w], &vec![y; 3 * h * w], 3, h, w);
    let want = (2.0 * x * y + 1e-4) / (x * x + y * y + 1e-4);
    assert!((s - want).abs() < 1e-12, "{s} vs {want}");
    let a = rand_img(3, 3 * h * w);
    assert!((ssim(&a, &a, 3, h, w) - 1.0).abs() < 1e-12);
    let noisy =
        |amp: f64| -> Vec<f64> { a.iter().zip(rand_img(4, a.len())).map(|(p, q)| p + amp * (q - 0.5)).collect() };
    let (s1, s2) = (ssim(&a, &noisy(0.1), 3, h, w), ssim(&a, &noisy(0.5), 3, h, w));
    assert!(1.0 > s1 && s1 > s2, "more noise, lower SSIM: {s1} {s2}");
    assert!((ssim(&a, &noisy(0.3), 3, h, w) - ssim(&noisy(0.3), &a, 3, h, w)).abs() < 1e-12, "symmetric");
    let inv: Vec<f64> = a.iter().map(|v| 1.0 - v).collect();
    assert!(ssim(&a, &inv, 3, h, w) < 0.0, "inverted structure");
    assert!(ssim(&a[..100], &a[..100], 1, 10, 10).is_nan(), "smaller than the window");
}

#[test]
fn denormalise_undoes_imagenet_normalisation() {
    // One pixel per channel: value 0 -> the mean; (1 - mean) / std -> 1; below -> clamped to 0.
    let x = [0.0f32, (1.0 - 0.456) / 0.224, -5.0];
    let y = denormalise(&x);
    assert!((y[0] - 0.485).abs() < 1e-6 && (y[1] - 1.0).abs() < 1e-6 && y[2] == 0.0, "{y:?}");
}

#[test]
fn the_person_region_and_its_psnr() {
    use geoaware::eval::{masked_psnr, person_mask, PERSON_THRESHOLD};
    // 2 channels x 4 pixels (CHW): pixel 1 differs by 0.2 in channel 0, pixel 3
    // by exactly the threshold (not in the region), pixel 2 by 0.15 in channel 1.
    let bg = vec![0.5; 8];
    let mut t = bg.clone();
    t[1] += 0.2;
    t[3] += PERSON_THRESHOLD;
    t[4 + 2] -= 0.15;
    assert_eq!(person_mask(&t, &bg, 4), vec![false, true, true, false]);
    let mask = person_mask(&t, &bg, 4);
    // Over the region (2 pixels x 2 channels): squared errors 0.04, 0, 0, 0.0225.
    let p = masked_psnr(&bg, &t, &mask).unwrap();
    assert!((p - 10.0 * (4.0f64 / 0.0625).log10()).abs() < 1e-9, "{p}");
    // Pixels outside the region do not count.
    let mut far = t.clone();
    far[0] = 0.0;
    assert_eq!(masked_psnr(&far, &t, &mask), Some(PSNR_CAP_DB));
    assert_eq!(masked_psnr(&t, &t, &[false; 4]), None, "an empty region has no PSNR");
}

#[test]
fn the_silhouette_iou() {
    use geoaware::eval::mask_iou;
    let (a, b) = ([true, true, false, false, true], [false, true, true, false, true]);
    assert_eq!(mask_iou(&a, &b), Some(2.0 / 4.0));
    assert_eq!(mask_iou(&a, &a), Some(1.0));
    assert_eq!(mask_iou(&a, &[false; 5]), Some(0.0));
    assert_eq!(mask_iou(&[false; 5], &[false; 5]), None, "two empty silhouettes have no IoU");
}

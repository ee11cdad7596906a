//! Shared test helpers: the shared GPU, tolerance checks, finite differences.
#![allow(dead_code)]

use std::sync::OnceLock;

use geoaware::gpu::{AdapterRequest, Gpu, KernelChoice};
pub use geoaware::rng::Rng;

/// The shared GPU for this test binary, or `None` (the test then returns
/// early after printing why). With `REQUIRE_GPU=1` a missing adapter fails.
pub fn gpu() -> Option<&'static Gpu> {
    static GPU: OnceLock<Option<Gpu>> = OnceLock::new();
    let g = GPU.get_or_init(|| match Gpu::new(&AdapterRequest::from_flag_or_env(None)) {
        Ok(g) => Some(g),
        Err(e) => {
            if std::env::var("REQUIRE_GPU").as_deref() == Ok("1") {
                panic!("REQUIRE_GPU=1 but no adapter: {e}");
            }
            None
        }
    });
    if g.is_none() {
        eprintln!("SKIP: no GPU adapter (set REQUIRE_GPU=1 to make this a failure)");
    }
    g.as_ref()
}

/// One GPU per kernel family, for tests that run every kernel twin against
/// the same references: `("plain", ..)` always (when an adapter exists), and
/// `("subgroup", ..)` when the adapter has subgroups of at least 8 lanes.
/// With `REQUIRE_SUBGROUPS=1` (set by `.ci/run`) a missing subgroup family
/// fails instead of being left out.
pub fn gpus() -> Vec<(&'static str, &'static Gpu)> {
    static PLAIN: OnceLock<Option<Gpu>> = OnceLock::new();
    static SUB: OnceLock<Option<Gpu>> = OnceLock::new();
    if gpu().is_none() {
        return Vec::new();
    }
    let open = |kernels: KernelChoice| {
        let req = AdapterRequest { kernels, ..AdapterRequest::from_flag_or_env(None) };
        Gpu::new(&req)
    };
    let plain = PLAIN.get_or_init(|| Some(open(KernelChoice::Plain).expect("opening the plain-kernel device")));
    let sub = SUB.get_or_init(|| match open(KernelChoice::Subgroup) {
        Ok(g) => Some(g),
        Err(e) => {
            if std::env::var("REQUIRE_SUBGROUPS").as_deref() == Ok("1") {
                panic!("REQUIRE_SUBGROUPS=1 but the subgroup kernels cannot run: {e}");
            }
            eprintln!("SKIP subgroup kernels: {e}");
            None
        }
    });
    let mut v = vec![("plain", plain.as_ref().unwrap())];
    if let Some(g) = sub.as_ref() {
        v.push(("subgroup", g));
    }
    v
}

/// Asserts `|got - want| <= atol + rtol * |want|` elementwise; reports the
/// worst element.
pub fn assert_close(what: &str, got: &[f32], want: &[f64], atol: f64, rtol: f64) {
    assert_eq!(got.len(), want.len(), "{what}: length {} vs {}", got.len(), want.len());
    let mut worst = (0usize, 0.0f64);
    for (i, (&g, &w)) in got.iter().zip(want).enumerate() {
        let g = g as f64;
        assert!(g.is_finite(), "{what}[{i}] is {g}");
        let excess = (g - w).abs() - (atol + rtol * w.abs());
        if excess > worst.1 {
            worst = (i, excess);
        }
    }
    if worst.1 > 0.0 {
        let i = worst.0;
        panic!("{what}: element {i} is {} but expected {} (atol {atol}, rtol {rtol})", got[i], want[i]);
    }
}

/// Same check for two f64 slices (CPU backward vs finite differences).
pub fn assert_close64(what: &str, got: &[f64], want: &[f64], atol: f64, rtol: f64) {
    assert_eq!(got.len(), want.len(), "{what}: length");
    for (i, (&g, &w)) in got.iter().zip(want).enumerate() {
        assert!(
            (g - w).abs() <= atol + rtol * w.abs(),
            "{what}: element {i} is {g} but expected {w} (atol {atol}, rtol {rtol})"
        );
    }
}

/// Central finite differences of the scalar `f` at `x`: `(f(x+h) - f(x-h)) / 2h`
/// for every coordinate.
pub fn finite_diff(x: &[f64], h: f64, f: impl Fn(&[f64]) -> f64) -> Vec<f64> {
    let mut xp = x.to_vec();
    (0..x.len())
        .map(|i| {
            xp[i] = x[i] + h;
            let fp = f(&xp);
            xp[i] = x[i] - h;
            let fm = f(&xp);
            xp[i] = x[i];
            (fp - fm) / (2.0 * h)
        })
        .collect()
}

/// `sum(a * b)`: turns a vector-valued forward into the scalar whose
/// gradient a backward computes when `b` is the upstream gradient.
pub fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

pub fn to64(v: &[f32]) -> Vec<f64> {
    v.iter().map(|&x| x as f64).collect()
}

pub fn to32(v: &[f64]) -> Vec<f32> {
    v.iter().map(|&x| x as f32).collect()
}

/// `n` values uniform in [-1, 1) from `seed`, exactly representable in f32
/// (so the GPU sees the same inputs as the f64 CPU reference).
pub fn rand_vec(seed: u64, n: usize) -> Vec<f64> {
    let mut r = Rng::new(seed);
    (0..n).map(|_| r.range(-1.0, 1.0) as f32 as f64).collect()
}

/// Whether the system ffmpeg runs; `false` (a skip, with a message) when it
/// does not, unless `REQUIRE_FFMPEG=1` (then a failure).
pub fn have_ffmpeg() -> bool {
    if geoaware::import::video::ffmpeg_available() {
        return true;
    }
    if std::env::var("REQUIRE_FFMPEG").is_ok_and(|v| v == "1") {
        panic!("REQUIRE_FFMPEG=1 but ffmpeg does not run (apt-get install ffmpeg, or tools/install_ffmpeg.sh)");
    }
    eprintln!("skipping: ffmpeg is not installed (tools/install_ffmpeg.sh)");
    false
}

//! Autotune: with `--kernels auto` the route of an op with several kernels
//! is measured the first time its shape is planned, the fastest kept and
//! cached on disk per device; a slowed route loses, the cache is read back
//! without measuring, a corrupt cache is ignored with a warning, and the
//! fixed table is used with autotune off or the family pinned.

mod common;
use std::path::Path;

use common::*;
use geoaware::gpu::{AdapterRequest, Autotune, AutotuneChoice, Gpu, KernelChoice, Tensor};
use geoaware::ops::conv::{self, cpu, Conv2dCfg};
use geoaware::ops::matmul;

const S1: Conv2dCfg = Conv2dCfg { stride: 1, pad: 1 };
/// The 3x3 convolution planned: n 2, c 8, 16 x 16, o 8.
const XS: [usize; 4] = [2, 8, 16, 16];
const WS: [usize; 4] = [8, 8, 3, 3];
const CONV_KEY: &str = "conv_forward n2 c8 16x16 o8 k3 s1 p1";
/// A delay no real difference between the two routes of this small
/// convolution comes near (each runs in about a millisecond here).
const SLOW_MS: f64 = 300.0;

/// A device with autotune `mode` and its cache at `cache`, or None where the
/// adapter cannot run both kernel families (nothing to choose between).
fn open(mode: AutotuneChoice, kernels: KernelChoice, cache: &Path) -> Option<Gpu> {
    gpu()?;
    let req = AdapterRequest {
        kernels,
        autotune: Some(mode),
        autotune_cache: Some(cache.to_path_buf()),
        ..AdapterRequest::from_flag_or_env(None)
    };
    let g = Gpu::new(&req).expect("opening the device");
    if !g.caps.subgroups_usable() && kernels != KernelChoice::Plain {
        if std::env::var("REQUIRE_SUBGROUPS").as_deref() == Ok("1") {
            panic!("REQUIRE_SUBGROUPS=1 but the adapter has no usable subgroups");
        }
        eprintln!("SKIP: one kernel family only, nothing to tune");
        return None;
    }
    Some(g)
}

/// `g` with `route` slowed by `ms` in every measurement.
fn slowed(g: Gpu, route: &str, ms: f64) -> Gpu {
    let mut g = g;
    let (path, key) = (g.autotune.path().map(Path::to_path_buf), g.autotune.device_key().to_string());
    g.autotune = Autotune::new(g.autotune.mode(), path, key).with_delay(route, ms);
    g
}

/// Plans and runs the convolution on `g`, checks it against the CPU
/// reference and returns the entry points it ran.
fn conv(g: &Gpu) -> Vec<String> {
    let x = rand_vec(1, XS.iter().product());
    let w = rand_vec(2, WS.iter().product());
    let up = |n: &str, s: &[usize], v: &[f64]| g.tensor_from(n, s, &to32(v)).unwrap();
    let (tx, tw) = (up("x", &XS, &x), up("w", &WS, &w));
    let ty: Tensor = g.tensor("y", &[2, 8, 16, 16]).unwrap();
    let plan = conv::conv2d_forward(g, &tx, &tw, None, &ty, S1).unwrap();
    g.run(&plan).unwrap();
    assert_close("y", &g.read(&ty).unwrap(), &cpu::conv2d_forward(&x, XS, &w, WS, None, S1), 1e-4, 1e-4);
    plan.entry_points().iter().map(|s| s.to_string()).collect()
}

/// A fresh scratch folder of this test.
fn scratch(name: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("geoaware-autotune-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn route_of(g: &Gpu, key: &str) -> String {
    g.autotune
        .entries()
        .get(key)
        .unwrap_or_else(|| panic!("no choice for {key}: {:?}", g.autotune.entries()))
        .route
        .clone()
}

fn cached(path: &Path, device: &str, key: &str) -> serde_json::Value {
    let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
    v["devices"][device][key].clone()
}

#[test]
fn a_slowed_route_loses_and_the_choice_is_cached_then_read_back() {
    let dir = scratch("slowed");
    let (a, b) = (dir.join("a.json"), dir.join("b.json"));
    let Some(g) = open(AutotuneChoice::On, KernelChoice::Auto, &a) else { return };
    conv(&g);
    let first = route_of(&g, CONV_KEY);
    assert_eq!(g.autotune.measured(), 1, "{:?}", g.autotune.entries());
    let entry = cached(&a, g.autotune.device_key(), CONV_KEY);
    assert_eq!(entry["route"], first.as_str(), "the cache holds the choice: {entry}");
    assert_eq!(entry["micros"].as_object().unwrap().len(), 2, "both candidates timed: {entry}");

    // The route that won, slowed: the other one wins, and the plan runs it.
    let g = slowed(open(AutotuneChoice::On, KernelChoice::Auto, &b).unwrap(), &first, SLOW_MS);
    let entries = conv(&g);
    let second = route_of(&g, CONV_KEY);
    assert_ne!(second, first, "a route slowed by {SLOW_MS} ms won");
    let sg = entries.iter().any(|e| e == "conv3x3_sg");
    assert_eq!(sg, second == "Subgroup3x3", "the plan runs the chosen route: {entries:?}");
    let entry = cached(&b, g.autotune.device_key(), CONV_KEY);
    assert_eq!(entry["route"], second.as_str());
    assert!(entry["micros"][&first].as_f64().unwrap() >= SLOW_MS * 1e3, "{entry}");

    // Read back: the cached choice is used even though it is now the slowed
    // one, and nothing is measured.
    let g = slowed(open(AutotuneChoice::On, KernelChoice::Auto, &b).unwrap(), &second, SLOW_MS);
    conv(&g);
    assert_eq!(route_of(&g, CONV_KEY), second);
    assert_eq!(g.autotune.measured(), 0, "read from the cache, not measured");
    assert!(g.autotune.warnings().is_empty(), "{:?}", g.autotune.warnings());
}

#[test]
fn a_corrupt_cache_is_ignored_with_a_warning_and_replaced() {
    let dir = scratch("corrupt");
    let c = dir.join("c.json");
    for bad in ["{not json", "{\"format\": 99, \"devices\": {}}", "[1, 2, 3]"] {
        std::fs::write(&c, bad).unwrap();
        let Some(g) = open(AutotuneChoice::On, KernelChoice::Auto, &c) else { return };
        let w = g.autotune.warnings();
        assert!(
            w.len() == 1 && w[0].contains("ignoring the autotune cache") && w[0].contains("c.json"),
            "{bad}: {w:?}"
        );
        conv(&g);
        assert_eq!(g.autotune.measured(), 1, "{bad}: measured again");
        let entry = cached(&c, g.autotune.device_key(), CONV_KEY);
        assert!(entry["route"].is_string(), "{bad}: the file was replaced by a valid one");
    }
}

#[test]
fn the_fixed_table_with_autotune_off_or_a_pinned_family() {
    let dir = scratch("fixed");
    let path = dir.join("never.json");
    for (mode, kernels) in [
        (AutotuneChoice::Off, KernelChoice::Auto),
        (AutotuneChoice::On, KernelChoice::Plain),
        (AutotuneChoice::On, KernelChoice::Subgroup),
    ] {
        let Some(g) = open(mode, kernels, &path) else { return };
        let entries = conv(&g);
        assert_eq!(g.autotune.measured(), 0, "{mode:?} {kernels:?}");
        let want = if g.caps.subgroup_kernels() { "conv3x3_sg" } else { "conv3x3_fast" };
        assert!(entries.iter().any(|e| e == want), "{mode:?} {kernels:?}: {entries:?}");
    }
    assert!(!path.exists(), "nothing was written");
}

#[test]
fn a_slowed_product_kernel_loses() {
    let dir = scratch("product");
    let (m, k, n) = (64, 32, 48);
    let a = rand_vec(3, m * k);
    let b = rand_vec(4, k * n);
    for slow in ["Subgroup", "Tiled"] {
        let path = dir.join(format!("{slow}.json"));
        let Some(g) = open(AutotuneChoice::On, KernelChoice::Auto, &path) else { return };
        let g = slowed(g, slow, SLOW_MS);
        let (ta, tb) =
            (g.tensor_from("a", &[m, k], &to32(&a)).unwrap(), g.tensor_from("b", &[k, n], &to32(&b)).unwrap());
        let tc = g.tensor("c", &[m, n]).unwrap();
        let plan = matmul::matmul(&g, &ta, &tb, &tc).unwrap();
        g.run(&plan).unwrap();
        assert_close("c", &g.read(&tc).unwrap(), &matmul::cpu::matmul(&a, &b, m, k, n), 2e-5, 2e-5);
        let sg = plan.entry_points().iter().any(|e| e.starts_with("mm_sg"));
        assert_eq!(sg, slow == "Tiled", "{slow} slowed: {:?} ({:?})", plan.entry_points(), g.autotune.entries());
    }
}

#[test]
fn devices_sharing_a_cache_run_the_first_stored_choice() {
    let dir = scratch("shared");
    let path = dir.join("shared.json");
    // Both open before either has measured.
    let Some(first) = open(AutotuneChoice::On, KernelChoice::Auto, &path) else { return };
    let second = open(AutotuneChoice::On, KernelChoice::Auto, &path).unwrap();
    conv(&first);
    let kept = route_of(&first, CONV_KEY);
    // The second finds the shape missing from what it read when it opened,
    // reads the file again and takes the first one's choice, measuring nothing.
    conv(&second);
    assert_eq!(route_of(&second, CONV_KEY), kept);
    assert_eq!(second.autotune.measured(), 0);
    assert!(!dir.join("shared.json.lock").exists(), "the lock file is removed");
}

/// `geoaware info` with `args` and the environment `env`: (exit code, output).
fn info(args: &[&str], env: &[(&str, &str)]) -> (Option<i32>, String) {
    let mut c = std::process::Command::new(env!("CARGO_BIN_EXE_geoaware"));
    c.args(args).arg("info").env_remove("GEOAWARE_AUTOTUNE").env_remove("GEOAWARE_KERNELS");
    for (k, v) in env {
        c.env(k, v);
    }
    let o = c.output().unwrap();
    (o.status.code(), format!("{}{}", String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr)))
}

#[test]
fn the_command_line_setting_and_its_errors() {
    if gpu().is_none() {
        return;
    }
    let dir = scratch("cli");
    let cache = dir.join("c.json");
    let cache = cache.to_str().unwrap();
    let (code, out) = info(&[], &[("GEOAWARE_AUTOTUNE_CACHE", cache)]);
    assert_eq!(code, Some(0), "{out}");
    assert!(out.contains("autotune: on") && out.contains(cache), "on by default, naming its cache: {out}");
    let (code, out) = info(&["--autotune", "off"], &[("GEOAWARE_AUTOTUNE", "on")]);
    assert_eq!(code, Some(0), "{out}");
    assert!(out.contains("autotune: off"), "the flag wins over the environment: {out}");
    let (code, out) = info(&["--autotune", "sometimes"], &[]);
    assert!(code == Some(1) && out.contains("--autotune") && out.contains("use on or off"), "{out}");
    let (code, out) = info(&[], &[("GEOAWARE_AUTOTUNE", "sometimes")]);
    assert!(code == Some(1) && out.contains("GEOAWARE_AUTOTUNE") && out.contains("use on or off"), "{out}");
    // A cache path that is a folder: a warning naming it, and the command goes on.
    let (code, out) = info(&[], &[("GEOAWARE_AUTOTUNE_CACHE", dir.to_str().unwrap())]);
    assert_eq!(code, Some(0), "{out}");
    assert!(out.contains("ignoring the autotune cache") && out.contains(dir.to_str().unwrap()), "{out}");
}

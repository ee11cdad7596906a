//! The subgroup kernels fill the adapter's subgroup: their workgroups are
//! sized from its subgroup size (`Caps::subgroup_lanes`, L), not fixed at 8
//! lanes, and give the CPU reference's results on shapes that span several
//! such workgroups with a partial last one. `tools/emulated_widths.sh` runs
//! this file at 4, 16, 32 and 64 lanes (lavapipe's `LP_NATIVE_VECTOR_WIDTH`);
//! at 8 lanes (lavapipe's default) L = 8. It also holds the reduced set of
//! product tests run at every emulated width.

mod common;
use common::*;
use geoaware::gpu::{Gpu, Plan, Tensor};
use geoaware::ops::conv::{self, cpu as conv_cpu, BwdInputRoute, Conv2dCfg, FwdRoute, WeightRoute};
use geoaware::ops::matmul::{self as mm, MmOptions, MmPath, MmTuning};

const S1: Conv2dCfg = Conv2dCfg { stride: 1, pad: 1 };

/// The GPU whose subgroup kernels are tested, or None (no adapter, or no
/// subgroups of at least 8 lanes; with `REQUIRE_SUBGROUPS=1` the latter fails).
fn subgroup_gpu() -> Option<&'static Gpu> {
    let gpu = gpu()?;
    if gpu.caps.subgroups_usable() {
        return Some(gpu);
    }
    let lanes = gpu.caps.subgroup_max_size;
    if std::env::var("REQUIRE_SUBGROUPS").as_deref() == Ok("1") {
        panic!("REQUIRE_SUBGROUPS=1 but the adapter's subgroups ({lanes} lanes) cannot run the subgroup kernels");
    }
    eprintln!("SKIP: no subgroups of at least 8 lanes (this adapter: {lanes})");
    None
}

/// The "WG" constant of every kernel of `plan` whose entry point starts with `entry`.
fn workgroups(plan: &Plan, entry: &str) -> Vec<u32> {
    plan.kernels().filter(|k| k.entry.starts_with(entry)).map(|k| k.constant("WG").unwrap() as u32).collect()
}

fn up(gpu: &Gpu, name: &str, shape: &[usize], v: &[f64]) -> Tensor {
    gpu.tensor_from(name, shape, &to32(v)).unwrap()
}

#[test]
fn ranges_and_missing_subgroups_are_handled_explicitly() {
    use geoaware::gpu::{Caps, KernelChoice};
    let caps = |subgroups, min, max| Caps {
        subgroups,
        subgroup_min_size: min,
        subgroup_max_size: max,
        choice: KernelChoice::Auto,
    };
    // Fixed sizes: one subgroup a workgroup.
    for lanes in [8, 16, 32, 64, 128] {
        let c = caps(true, lanes, lanes);
        assert!(c.subgroups_usable() && c.subgroup_kernels());
        assert_eq!(c.subgroup_lanes(), lanes);
    }
    // A range (Intel's 8..32): sized to the largest, so that whole
    // subgroups of any size in the range fill it.
    assert_eq!(caps(true, 8, 32).subgroup_lanes(), 32);
    assert!(caps(true, 8, 32).subgroups_usable());
    // A range reaching below 8 lanes, 4-lane subgroups, or none: the plain kernels.
    for c in [caps(true, 4, 32), caps(true, 4, 4), caps(false, 0, 0), caps(false, 32, 32)] {
        assert!(!c.subgroups_usable() && !c.subgroup_kernels(), "{c:?}");
        assert_eq!(c.family(), "plain", "{c:?}");
    }
    // Wider than any workgroup the kernels are sized to.
    assert_eq!(caps(true, 256, 256).subgroup_lanes(), 128);
}

#[test]
fn the_lanes_are_the_adapters_largest_subgroup_size() {
    let Some(gpu) = subgroup_gpu() else { return };
    let caps = gpu.caps;
    assert_eq!(caps.subgroup_lanes(), caps.subgroup_max_size.clamp(8, 128));
    eprintln!(
        "subgroups {}..{} lanes: workgroups of {}",
        caps.subgroup_min_size,
        caps.subgroup_max_size,
        caps.subgroup_lanes()
    );
}

#[test]
fn the_products_workgroups_are_one_subgroup() {
    let Some(gpu) = subgroup_gpu() else { return };
    let l = gpu.caps.subgroup_lanes() as usize;
    let opt = MmOptions { path: MmPath::Subgroup, ..Default::default() };
    // (rows, inner, cols, entry): lanes on rows over two row blocks of 4 L
    // rows (the second partial), then lanes on columns over two column
    // blocks of 8 L columns, 16 rows and 8 rows a workgroup.
    for (rows, inner, cols, entry) in
        [(4 * l + 4, 12, 36, "mm_sg"), (12, 8, 8 * l + 4, "mm_sg_cols16"), (5, 8, 8 * l + 4, "mm_sg_cols")]
    {
        let a = rand_vec(rows as u64, rows * inner);
        let b = rand_vec(cols as u64 + 1, inner * cols);
        let (ta, tb) = (up(gpu, "a", &[rows, inner], &a), up(gpu, "b", &[inner, cols], &b));
        let tc = gpu.tensor("c", &[rows, cols]).unwrap();
        let plan = mm::matmul_with(gpu, &ta, &tb, &tc, &opt).unwrap();
        let what = format!("{rows}x{inner} times {inner}x{cols}");
        let entry_wgs: Vec<u32> =
            plan.kernels().filter(|k| k.entry == entry).map(|k| k.constant("WG").unwrap() as u32).collect();
        assert_eq!(entry_wgs, vec![l as u32], "{what}: one {entry} kernel of {l} lanes ({:?})", plan.entry_points());
        gpu.run(&plan).unwrap();
        assert_close(&what, &gpu.read(&tc).unwrap(), &mm::cpu::matmul(&a, &b, rows, inner, cols), 2e-5, 2e-5);
    }
}

#[test]
fn the_3x3_kernels_workgroups_are_one_subgroup() {
    let Some(gpu) = subgroup_gpu() else { return };
    let l = gpu.caps.subgroup_lanes() as usize;
    // o = 2 L + 8: two lanes' channels a lane (PAIR) over two channel blocks,
    // the second partial; c = L + 4: the input gradient (c outputs) also
    // pairs, and the weight gradient's lanes (over c) span two subgroups'
    // worth, rounded up to whole subgroups.
    let (n, c, hw, o) = (1, l + 4, 8, 2 * l + 8);
    let (xs, ws, ys) = ([n, c, hw, hw], [o, c, 3, 3], [n, o, hw, hw]);
    let x = rand_vec(1, xs.iter().product());
    let w = rand_vec(2, ws.iter().product());
    let b = rand_vec(3, o);
    let dy = rand_vec(4, ys.iter().product());
    let (tx, tw, tb, tdy) =
        (up(gpu, "x", &xs, &x), up(gpu, "w", &ws, &w), up(gpu, "b", &[o], &b), up(gpu, "dy", &ys, &dy));
    let (ty, tdx) = (gpu.tensor("y", &ys).unwrap(), gpu.tensor("dx", &xs).unwrap());
    let (tdw, tdb) = (gpu.tensor("dw", &ws).unwrap(), gpu.tensor("db", &[o]).unwrap());
    let what = format!("3x3 conv c{c} o{o} at {l} lanes");

    let fwd = conv::conv2d_forward_on(gpu, &tx, &tw, Some(&tb), &ty, S1, FwdRoute::Subgroup3x3).unwrap();
    assert_eq!(workgroups(&fwd, "conv3x3_sg"), vec![l as u32], "{what}: forward");
    gpu.run(&fwd).unwrap();
    assert_close(
        &format!("{what}: y"),
        &gpu.read(&ty).unwrap(),
        &conv_cpu::conv2d_forward(&x, xs, &w, ws, Some(&b[..]), S1),
        1e-4,
        1e-4,
    );

    let bwd = conv::conv2d_backward_input_on(gpu, &tdy, &tw, &tdx, S1, BwdInputRoute::Subgroup3x3).unwrap();
    assert_eq!(workgroups(&bwd, "conv3x3_sg"), vec![l as u32], "{what}: input gradient");
    gpu.run(&bwd).unwrap();
    assert_close(
        &format!("{what}: dx"),
        &gpu.read(&tdx).unwrap(),
        &conv_cpu::conv2d_backward_input(&dy, &w, ws, xs, S1),
        1e-4,
        1e-4,
    );

    let wgt = conv::conv2d_backward_weight_on(gpu, &tx, &tdy, &tdw, Some(&tdb), S1, WeightRoute::Subgroup3x3).unwrap();
    let wgs = workgroups(&wgt, "conv3x3_bwd_weight_sg");
    assert_eq!(wgs.len(), 1, "{what}: {:?}", wgt.entry_points());
    assert!(wgs[0] as usize % l == 0 && wgs[0] as usize >= c.min(64), "{what}: weight gradient of {} lanes", wgs[0]);
    gpu.run(&wgt).unwrap();
    let (dw_ref, db_ref) = conv_cpu::conv2d_backward_weight(&x, xs, &dy, ys, 3, S1);
    assert_close(&format!("{what}: dw"), &gpu.read(&tdw).unwrap(), &dw_ref, 1e-4, 1e-4);
    assert_close(&format!("{what}: db"), &gpu.read(&tdb).unwrap(), &db_ref, 1e-4, 1e-4);
}

/// Every kernel of the products once, at whatever width the adapter has:
/// the general and tiled kernels (with split-K and its reduce), and the
/// subgroup ones with B read transposed (the forward), A read transposed
/// (the weight gradient, on rows and on columns), each fused epilogue
/// (bias, ReLU6, the ReLU6 mask) and split-K. The reduced set
/// `tools/emulated_widths.sh` runs in place of `tests/ops_matmul.rs`, whose
/// full set takes 6 minutes to compile at 32 lanes: each pipeline here is
/// a different kernel or specialisation.
#[test]
fn every_product_kernel_matches_the_cpu_reference() {
    let Some(gpu) = gpu() else { return };
    let sub = gpu.caps.subgroups_usable();
    let l = if sub { gpu.caps.subgroup_lanes() as usize } else { 8 };
    let opt = |path| MmOptions { path, ..Default::default() };
    let split = |path| MmOptions { path, tuning: MmTuning { splits: Some(3), ..Default::default() } };
    // (m, k, n) = (4 L + 4, 12, 20): lanes on rows in the forward and the
    // input gradient (a partial row block), on 16-row columns with A
    // transposed in the weight gradient (20 rows of d_w, inner 4 L + 4).
    let (m, k, n) = (4 * l + 4, 12, 20);
    let x = rand_vec(11, m * k);
    let w = rand_vec(12, n * k);
    let b = rand_vec(13, n);
    let dy = rand_vec(14, m * n);
    // The ReLU6 output the masked input gradient reads: values below 0,
    // inside (0, 6) and above 6.
    let relu_out: Vec<f64> = rand_vec(15, m * k).iter().map(|v| 4.0 * v + 3.0).collect();
    let (tx, tw, tb, tdy) =
        (up(gpu, "x", &[m, k], &x), up(gpu, "w", &[n, k], &w), up(gpu, "b", &[n], &b), up(gpu, "dy", &[m, n], &dy));
    let tm = up(gpu, "m", &[m, k], &relu_out);
    let (ty, tdx) = (gpu.tensor("y", &[m, n]).unwrap(), gpu.tensor("dx", &[m, k]).unwrap());
    let (tdw, tdb) = (gpu.tensor("dw", &[n, k]).unwrap(), gpu.tensor("db", &[n]).unwrap());
    let y_ref = mm::cpu::linear_forward(&x, &w, Some(&b), m, k, n);
    let y6_ref: Vec<f64> = y_ref.iter().map(|v| v.clamp(0.0, 6.0)).collect();
    let dx_ref = mm::cpu::linear_backward_input(&dy, &w, m, k, n);
    let dx6_ref: Vec<f64> =
        dx_ref.iter().zip(&relu_out).map(|(g, o)| if *o > 0.0 && *o < 6.0 { *g } else { 0.0 }).collect();
    let (dw_ref, db_ref) = mm::cpu::linear_backward_weight(&x, &dy, m, k, n);
    let check = |what: &str, plan: Plan, t: &Tensor, want: &[f64]| {
        gpu.run(&plan).unwrap();
        assert_close(&format!("{what} {m}x{k}x{n} at {l} lanes"), &gpu.read(t).unwrap(), want, 2e-5, 2e-5);
    };
    // The plain kernels: general, tiled, tiled with split-K.
    for (name, o) in
        [("general", opt(MmPath::General)), ("tiled", opt(MmPath::Tiled)), ("tiled split3", split(MmPath::Tiled))]
    {
        check(
            &format!("y + bias, {name}"),
            mm::linear_forward_with(gpu, &tx, &tw, Some(&tb), &ty, &o).unwrap(),
            &ty,
            &y_ref,
        );
    }
    check(
        "dw, tiled split3",
        mm::linear_backward_weight_with(gpu, &tx, &tdy, &tdw, Some(&tdb), &split(MmPath::Tiled)).unwrap(),
        &tdw,
        &dw_ref,
    );
    assert_close("db, tiled split3", &gpu.read(&tdb).unwrap(), &db_ref, 2e-5, 2e-5);
    if !sub {
        return;
    }
    let sg = opt(MmPath::Subgroup);
    check("y + bias, subgroup", mm::linear_forward_with(gpu, &tx, &tw, Some(&tb), &ty, &sg).unwrap(), &ty, &y_ref);
    check(
        "relu6(y), subgroup",
        mm::linear_forward_relu6_with(gpu, &tx, &tw, Some(&tb), &ty, &sg).unwrap(),
        &ty,
        &y6_ref,
    );
    check("dx, subgroup", mm::linear_backward_input_with(gpu, &tdy, &tw, &tdx, &sg).unwrap(), &tdx, &dx_ref);
    let masked = mm::linear_backward_input_relu6_with(gpu, &tdy, &tw, &tdx, &tm, &sg).unwrap();
    check("masked dx, subgroup", masked, &tdx, &dx6_ref);
    for (name, o) in [("subgroup", sg), ("subgroup split3", split(MmPath::Subgroup))] {
        check(
            &format!("dw, {name}"),
            mm::linear_backward_weight_with(gpu, &tx, &tdy, &tdw, Some(&tdb), &o).unwrap(),
            &tdw,
            &dw_ref,
        );
        assert_close(&format!("db, {name}"), &gpu.read(&tdb).unwrap(), &db_ref, 2e-5, 2e-5);
    }
    // The weight gradient of (12, 8, 4 L + 8): lanes on rows with A
    // transposed (4 L + 8 rows of d_w), columns first (inner 12).
    let (m, k, n) = (12, 8, 4 * l + 8);
    let x = rand_vec(21, m * k);
    let dy = rand_vec(22, m * n);
    let (tx, tdy) = (up(gpu, "x", &[m, k], &x), up(gpu, "dy", &[m, n], &dy));
    let (tdw, tdb) = (gpu.tensor("dw", &[n, k]).unwrap(), gpu.tensor("db", &[n]).unwrap());
    let (dw_ref, db_ref) = mm::cpu::linear_backward_weight(&x, &dy, m, k, n);
    gpu.run(&mm::linear_backward_weight_with(gpu, &tx, &tdy, &tdw, Some(&tdb), &sg).unwrap()).unwrap();
    assert_close(&format!("dw {m}x{k}x{n} at {l} lanes"), &gpu.read(&tdw).unwrap(), &dw_ref, 2e-5, 2e-5);
    assert_close(&format!("db {m}x{k}x{n} at {l} lanes"), &gpu.read(&tdb).unwrap(), &db_ref, 2e-5, 2e-5);
}

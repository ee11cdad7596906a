//! The convolution's routes as data: the choice is a pure function of the
//! shape and the adapter's capabilities (tested here without a GPU), a route
//! can be forced, a forced route that cannot run the shape is refused, and
//! every route gives the CPU reference's result.

mod common;
use common::*;
use geoaware::ops::conv::{
    self, bwd_input_route, bwd_weight_route, cpu, fwd_route, route_refusal, BwdInputRoute, Conv2dCfg, ConvGeom,
    FwdRoute, Route, RouteCaps, WeightRoute,
};

const SUBGROUP: RouteCaps = RouteCaps { subgroup_kernels: true, subgroups_usable: true, max_binding_bytes: 128 << 20 };
const PLAIN: RouteCaps = RouteCaps { subgroup_kernels: false, subgroups_usable: true, max_binding_bytes: 128 << 20 };
const NO_SUBGROUPS: RouteCaps = RouteCaps { subgroup_kernels: false, subgroups_usable: false, ..SUBGROUP };
const S1: Conv2dCfg = Conv2dCfg { stride: 1, pad: 1 };
const S2: Conv2dCfg = Conv2dCfg { stride: 2, pad: 0 };

fn g(n: usize, c: usize, hw: usize, o: usize, k: usize, cfg: Conv2dCfg) -> ConvGeom {
    ConvGeom::conv2d(n, c, hw, hw, o, k, cfg)
}

#[test]
fn each_shape_takes_its_route_on_each_family() {
    let c3 = g(8, 16, 32, 16, 3, S1); // the U-Net's 3x3 blocks
    let c1 = g(8, 8, 64, 3, 1, Conv2dCfg { stride: 1, pad: 0 }); // the output layer
    let c2 = g(8, 64, 16, 64, 2, S2); // the transposed up-convolutions' core
    let c7 = g(2, 3, 64, 64, 7, Conv2dCfg { stride: 2, pad: 3 }); // ResNet-18's first conv
    let odd = g(1, 3, 5, 4, 3, S1); // width not a multiple of 4
    assert_eq!(fwd_route(c3, SUBGROUP), FwdRoute::Subgroup3x3);
    assert_eq!(fwd_route(c3, PLAIN), FwdRoute::Fast3x3);
    assert_eq!(fwd_route(c1, SUBGROUP), FwdRoute::Fast1x1);
    assert_eq!(fwd_route(c2, SUBGROUP), FwdRoute::Im2col);
    assert_eq!(fwd_route(c2, PLAIN), FwdRoute::Down2x2);
    assert_eq!(fwd_route(c7, SUBGROUP), FwdRoute::Im2col);
    assert_eq!(fwd_route(c7, PLAIN), FwdRoute::General);
    assert_eq!(fwd_route(odd, SUBGROUP), FwdRoute::Im2col);
    assert_eq!(fwd_route(odd, NO_SUBGROUPS), FwdRoute::General);

    assert_eq!(bwd_input_route(c3, SUBGROUP), BwdInputRoute::Subgroup3x3);
    assert_eq!(bwd_input_route(c3, PLAIN), BwdInputRoute::Fast3x3);
    assert_eq!(bwd_input_route(c1, PLAIN), BwdInputRoute::Fast1x1);
    assert_eq!(bwd_input_route(c2, SUBGROUP), BwdInputRoute::Im2col);
    assert_eq!(bwd_input_route(c2, PLAIN), BwdInputRoute::Up2x2);
    assert_eq!(bwd_input_route(c7, PLAIN), BwdInputRoute::General);

    assert_eq!(bwd_weight_route(c3, SUBGROUP), WeightRoute::Subgroup3x3);
    assert_eq!(bwd_weight_route(c3, PLAIN), WeightRoute::Fast3x3);
    assert_eq!(bwd_weight_route(c2, SUBGROUP), WeightRoute::Im2col);
    assert_eq!(bwd_weight_route(c2, PLAIN), WeightRoute::Fast2x2);
    assert_eq!(bwd_weight_route(c7, SUBGROUP), WeightRoute::General);
    assert_eq!(bwd_weight_route(c1, SUBGROUP), WeightRoute::General);
}

#[test]
fn the_im2col_route_needs_its_tensors_within_one_binding() {
    let big = g(8, 256, 64, 256, 2, S2);
    let small_binding = RouteCaps { max_binding_bytes: 1 << 20, ..SUBGROUP };
    assert_eq!(fwd_route(big, SUBGROUP), FwdRoute::Im2col);
    assert_eq!(fwd_route(big, small_binding), FwdRoute::Down2x2, "too large for one binding: the direct kernel");
    assert_eq!(bwd_weight_route(big, small_binding), WeightRoute::Fast2x2);
    assert!(route_refusal(Route::Fwd(FwdRoute::Im2col), big, small_binding).is_some());
}

#[test]
fn a_route_that_cannot_run_the_shape_is_refused_with_the_reason() {
    let c7 = g(2, 3, 64, 64, 7, Conv2dCfg { stride: 2, pad: 3 });
    let c3 = g(8, 16, 32, 16, 3, S1);
    for (route, want) in [
        (Route::Fwd(FwdRoute::Fast3x3), "3x3, stride 1"),
        (Route::Fwd(FwdRoute::Fast1x1), "1x1"),
        (Route::Fwd(FwdRoute::Down2x2), "2x2, stride 2"),
        (Route::BwdInput(BwdInputRoute::Up2x2), "exact halving"),
        (Route::Weight(WeightRoute::Im2col), "2x2, stride 2"),
    ] {
        let m = route_refusal(route, c7, SUBGROUP).unwrap_or_else(|| panic!("{route:?} accepted a 7x7 conv"));
        assert!(m.contains(want), "{m}");
    }
    assert!(route_refusal(Route::Fwd(FwdRoute::Subgroup3x3), c3, NO_SUBGROUPS).unwrap().contains("subgroups"));
    assert_eq!(route_refusal(Route::Fwd(FwdRoute::Subgroup3x3), c3, PLAIN), None, "forced onto the plain family");
    for r in
        [Route::Fwd(FwdRoute::General), Route::BwdInput(BwdInputRoute::General), Route::Weight(WeightRoute::General)]
    {
        assert_eq!(route_refusal(r, c7, NO_SUBGROUPS), None, "the general kernels run any shape");
    }
}

/// Every route that can run the shape, forced, against the CPU reference.
fn check_all_routes(n: usize, c: usize, hw: usize, o: usize, k: usize, cfg: Conv2dCfg, seed: u64) -> Vec<String> {
    let Some(gpu) = gpu() else { return vec![] };
    let caps = RouteCaps::of(gpu);
    let geom = ConvGeom::conv2d(n, c, hw, hw, o, k, cfg);
    let (xs, ws, ys) = ([n, c, hw, hw], [o, c, k, k], [n, o, geom.oh, geom.ow]);
    let x = rand_vec(seed, xs.iter().product());
    let wt = rand_vec(seed + 1, ws.iter().product());
    let b = rand_vec(seed + 2, o);
    let dy = rand_vec(seed + 3, ys.iter().product());
    let t = |name: &str, shape: &[usize], v: &[f64]| gpu.tensor_from(name, shape, &to32(v)).unwrap();
    let (tx, tw, tb, tdy) = (t("x", &xs, &x), t("w", &ws, &wt), t("b", &[o], &b), t("dy", &ys, &dy));
    let (ty, tdx, tdw, tdb) = (t("y", &ys, &dy), t("dx", &xs, &x), t("dw", &ws, &wt), t("db", &[o], &b));
    let what = format!("n{n} c{c} {hw}x{hw} o{o} k{k} {cfg:?}");
    let mut ran = Vec::new();
    let y_ref = cpu::conv2d_forward(&x, xs, &wt, ws, Some(&b[..]), cfg);
    for r in [
        FwdRoute::Subgroup3x3,
        FwdRoute::Fast1x1,
        FwdRoute::Im2col,
        FwdRoute::Fast3x3,
        FwdRoute::Down2x2,
        FwdRoute::General,
    ] {
        let p = conv::conv2d_forward_on(gpu, &tx, &tw, Some(&tb), &ty, cfg, r);
        if route_refusal(Route::Fwd(r), geom, caps).is_some() {
            assert!(p.is_err(), "{what}: {r:?} refused");
            continue;
        }
        gpu.run(&p.unwrap()).unwrap();
        assert_close(&format!("{what}: y on {r:?}"), &gpu.read(&ty).unwrap(), &y_ref, 1e-4, 1e-4);
        ran.push(format!("{:?}", Route::Fwd(r)));
    }
    let dx_ref = cpu::conv2d_backward_input(&dy, &wt, ws, xs, cfg);
    for r in [
        BwdInputRoute::Subgroup3x3,
        BwdInputRoute::Fast1x1,
        BwdInputRoute::Fast3x3,
        BwdInputRoute::Im2col,
        BwdInputRoute::Up2x2,
        BwdInputRoute::General,
    ] {
        let p = conv::conv2d_backward_input_on(gpu, &tdy, &tw, &tdx, cfg, r);
        if route_refusal(Route::BwdInput(r), geom, caps).is_some() {
            assert!(p.is_err(), "{what}: {r:?} refused");
            continue;
        }
        gpu.run(&p.unwrap()).unwrap();
        assert_close(&format!("{what}: dx on {r:?}"), &gpu.read(&tdx).unwrap(), &dx_ref, 1e-4, 1e-4);
        ran.push(format!("{:?}", Route::BwdInput(r)));
    }
    let (dw_ref, db_ref) = cpu::conv2d_backward_weight(&x, xs, &dy, ys, k, cfg);
    for r in [
        WeightRoute::Im2col,
        WeightRoute::Subgroup3x3,
        WeightRoute::Fast3x3,
        WeightRoute::Fast2x2,
        WeightRoute::General,
    ] {
        let p = conv::conv2d_backward_weight_on(gpu, &tx, &tdy, &tdw, Some(&tdb), cfg, r);
        if route_refusal(Route::Weight(r), geom, caps).is_some() {
            assert!(p.is_err(), "{what}: {r:?} refused");
            continue;
        }
        gpu.run(&p.unwrap()).unwrap();
        assert_close(&format!("{what}: dw on {r:?}"), &gpu.read(&tdw).unwrap(), &dw_ref, 1e-4, 1e-4);
        assert_close(&format!("{what}: db on {r:?}"), &gpu.read(&tdb).unwrap(), &db_ref, 1e-4, 1e-4);
        ran.push(format!("{:?}", Route::Weight(r)));
    }
    ran
}

#[test]
fn every_forced_route_matches_the_cpu_reference() {
    if gpu().is_none() {
        return;
    }
    let mut ran = std::collections::BTreeSet::new();
    // 3x3 stride 1: both 3x3 kernels of each pass, im2col, general.
    ran.extend(check_all_routes(2, 5, 8, 9, 3, S1, 11));
    // 2x2 stride 2: the 2x2 kernels, im2col, general.
    ran.extend(check_all_routes(2, 6, 16, 8, 2, S2, 21));
    // 1x1: the 1x1 kernel, im2col, general.
    ran.extend(check_all_routes(2, 6, 4, 5, 1, Conv2dCfg { stride: 1, pad: 0 }, 31));
    // A shape only the general and im2col routes take.
    ran.extend(check_all_routes(1, 3, 9, 4, 3, Conv2dCfg { stride: 2, pad: 1 }, 41));
    // Every route ran on some shape: 6 forward, 6 input-gradient and 5
    // weight-gradient routes (the 3 subgroup ones need subgroups).
    let sub = gpu().is_some_and(|g| g.caps.subgroups_usable());
    assert_eq!(ran.len(), if sub { 17 } else { 14 }, "{ran:?}");
}

//! The raster plotting module: font, ticks, line plots, image sheets, PNG files (CPU only).

use std::path::PathBuf;

use geoaware::plot::*;
use image::{Rgb, RgbImage};

const RED: [u8; 3] = [220, 20, 20];
const BLUE: [u8; 3] = [20, 20, 220];

fn tmp_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("geoaware-plot-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Bounding box (x0, y0, x1, y1) inclusive of the pixels of `color`, if any.
fn bbox(img: &RgbImage, color: [u8; 3]) -> Option<(u32, u32, u32, u32)> {
    img.enumerate_pixels().filter(|(_, _, p)| p.0 == color).fold(None, |b, (x, y, _)| {
        Some(b.map_or((x, y, x, y), |(a, c, d, e): (u32, u32, u32, u32)| (a.min(x), c.min(y), d.max(x), e.max(y))))
    })
}

fn pixels_of(img: &RgbImage, color: [u8; 3]) -> Vec<(u32, u32)> {
    img.enumerate_pixels().filter(|(_, _, p)| p.0 == color).map(|(x, y, _)| (x, y)).collect()
}

fn series(points: Vec<(f64, f64)>, color: [u8; 3]) -> Series {
    Series { name: String::new(), points, color, markers: false }
}

fn plot(series: Vec<Series>) -> LinePlot {
    LinePlot { title: "loss".into(), x_label: "step".into(), y_label: "L1".into(), series, ..Default::default() }
}

/// Every pixel of `color` inside the box lies within `tol` px of the line
/// through (left, bottom) + f * (right - left, top - bottom); the line covers
/// most columns of the box.
fn assert_on_diagonal(img: &RgbImage, a: PlotArea, color: [u8; 3], tol: f64) {
    let px = pixels_of(img, color);
    let (w, h) = ((a.right - a.left) as f64, (a.bottom - a.top) as f64);
    for &(x, y) in &px {
        assert!(x >= a.left && x <= a.right && y >= a.top && y <= a.bottom, "({x}, {y}) outside {a:?}");
        let expect = a.bottom as f64 - (x - a.left) as f64 / w * h;
        let dist = (y as f64 - expect).abs() * w / w.hypot(h); // perpendicular
        assert!(dist <= tol, "({x}, {y}) is {dist:.1} px off the diagonal (y {expect:.1} expected)");
    }
    let cols: std::collections::BTreeSet<u32> = px.iter().map(|p| p.0).collect();
    assert!(cols.len() as f64 >= 0.9 * w, "line covers {} of {w} columns", cols.len());
}

#[test]
fn text_draws_ink_and_width_matches_extent() {
    assert_eq!(text_width("", 2), 0);
    assert_eq!(text_width("A", 1), 5);
    assert_eq!(text_width("Hm0", 3), (3 * 6 - 1) * 3);
    assert_eq!(text_height(2), 16);
    for scale in [1, 2, 3] {
        let mut img = RgbImage::from_pixel(200, 60, Rgb([255; 3]));
        draw_text(&mut img, 7, 5, "H1e-3M", RED, scale);
        let (x0, y0, x1, _) = bbox(&img, RED).expect("no ink drawn");
        assert_eq!((x0, x1 - x0 + 1), (7, text_width("H1e-3M", scale)), "scale {scale}");
        assert_eq!(y0, 5);
        let ink = pixels_of(&img, RED).len() as u32;
        assert!(ink > 20 * scale * scale && ink < 6 * 35 * scale * scale, "{ink} ink pixels");
        // only the colour and the background
        assert!(img.pixels().all(|p| p.0 == RED || p.0 == [255; 3]));
    }
    let mut v = RgbImage::from_pixel(40, 100, Rgb([255; 3]));
    draw_text_vertical(&mut v, 3, 10, "HM", BLUE, 2);
    let (x0, y0, _, y1) = bbox(&v, BLUE).unwrap();
    assert_eq!((x0, y0, y1 - y0 + 1), (3, 10, text_width("HM", 2)));
    // distinct glyphs differ; non-ASCII draws as '?'
    let draw = |t: &str| {
        let mut i = RgbImage::new(20, 10);
        draw_text(&mut i, 0, 0, t, [255; 3], 1);
        i
    };
    assert_ne!(draw("0"), draw("8"));
    assert_ne!(draw("e"), draw("c"));
    assert_eq!(draw("é"), draw("?"));
}

#[test]
fn text_off_image_is_clipped_without_panic() {
    let mut img = RgbImage::from_pixel(10, 10, Rgb([255; 3]));
    draw_text(&mut img, -1000, -1000, "far away", RED, 1);
    draw_text(&mut img, i32::MAX - 3, i32::MIN, "edge", RED, u32::MAX);
    assert!(bbox(&img, RED).is_none());
    draw_text(&mut img, -3, 2, "W", RED, 1);
    assert!(bbox(&img, RED).is_some());
    draw_text(&mut RgbImage::new(0, 0), 0, 0, "x", RED, 0);
}

#[test]
fn linear_ticks_are_nice() {
    let t = ticks(0.0, 1.0, false);
    assert_eq!((t.lo, t.hi), (0.0, 1.0));
    let labels: Vec<&str> = t.ticks.iter().map(|(_, s)| s.as_str()).collect();
    assert_eq!(labels, ["0.0", "0.2", "0.4", "0.6", "0.8", "1.0"]);
    let t = ticks(3.0, 97.0, false);
    assert_eq!((t.lo, t.hi), (0.0, 100.0));
    assert_eq!(t.ticks.iter().map(|(_, s)| s.as_str()).collect::<Vec<_>>(), ["0", "20", "40", "60", "80", "100"]);
    let t = ticks(-0.013, 0.004, false);
    assert!(t.lo <= -0.013 && t.hi >= 0.004 && t.ticks.len() >= 4 && t.ticks.len() <= 11, "{t:?}");
    assert!(t.ticks.iter().any(|(v, s)| *v == 0.0 && s == "0.000"), "{t:?}");
    let t = ticks(2e-6, 9e-6, false);
    assert!(t.ticks.iter().any(|(_, s)| s == "4e-6"), "{t:?}");
    let t = ticks(0.0, 3e7, false);
    assert!(t.ticks.iter().any(|(_, s)| s == "1e7"), "{t:?}");
}

#[test]
fn log_ticks_are_decades() {
    let t = ticks(0.002, 500.0, true);
    assert_eq!((t.lo, t.hi), (0.001, 1000.0));
    let labels: Vec<&str> = t.ticks.iter().map(|(_, s)| s.as_str()).collect();
    assert_eq!(labels, ["0.001", "0.01", "0.1", "1", "10", "100", "1000"]);
    let t = ticks(3e-7, 2e-5, true);
    assert_eq!(t.ticks.iter().map(|(_, s)| s.as_str()).collect::<Vec<_>>(), ["1e-7", "1e-6", "1e-5", "1e-4"]);
    let t = ticks(1e-30, 1e30, true);
    assert!(t.ticks.len() <= 9 && t.ticks.len() >= 5, "{t:?}");
    assert!(t.lo <= 1e-30 && t.hi >= 1e30);
}

#[test]
fn degenerate_tick_ranges_are_padded() {
    for (lo, hi, log) in
        [(5.0, 5.0, false), (0.0, 0.0, false), (-1e-12, -1e-12, false), (1.0, 1.0, true), (100.0, 100.0, true)]
    {
        let t = ticks(lo, hi, log);
        assert!(t.lo < lo && t.hi > hi, "{lo}..{hi} log {log}: {t:?}");
        assert!(t.ticks.len() >= 2);
    }
    for (lo, hi, log) in [
        (f64::NAN, 1.0, false),
        (1.0, f64::INFINITY, false),
        (2.0, 1.0, false),
        (-1.0, 10.0, true),
        (1e308, f64::MAX, false),
    ] {
        let t = ticks(lo, hi, log);
        assert!(t.lo.is_finite() && t.hi.is_finite() && t.lo < t.hi && !t.ticks.is_empty(), "{lo}..{hi}: {t:?}");
    }
}

#[test]
fn line_y_equals_x_follows_the_diagonal() {
    let p = plot(vec![series((0..=50).map(|i| (i as f64 / 50.0, i as f64 / 50.0)).collect(), RED)]);
    let (img, area) = p.render_with_area(640, 480);
    assert_eq!(img.dimensions(), (640, 480));
    let a = area.expect("no axes box");
    assert!(a.right - a.left > 400 && a.bottom - a.top > 300, "{a:?}");
    assert_eq!(img.get_pixel(a.left, a.bottom).0, [0, 0, 0]); // box corner
    assert_eq!(img.get_pixel(a.left + 3, a.top + 3).0, [255; 3]); // no legend for one unnamed series
    assert_on_diagonal(&img, a, RED, 2.0);
    assert_eq!(img, p.render(640, 480));
}

#[test]
fn log_axes_straighten_exponentials_and_drop_non_positive() {
    let mut pts: Vec<(f64, f64)> = (0..=30).map(|i| (i as f64 / 10.0, 10f64.powf(i as f64 / 10.0))).collect();
    pts.push((3.0, 0.0));
    pts.push((3.0, -5.0));
    let p = LinePlot { log_y: true, ..plot(vec![series(pts.clone(), RED)]) };
    let (img, a) = p.render_with_area(600, 400);
    assert_on_diagonal(&img, a.unwrap(), RED, 2.0);
    // x = 10^t on log x, y = t: the same diagonal, with points at x <= 0 skipped
    let mut pts: Vec<(f64, f64)> = pts.iter().map(|&(t, y)| (y, t)).collect();
    pts.insert(0, (-1.0, 0.0));
    let p = LinePlot { log_x: true, ..plot(vec![series(pts, BLUE)]) };
    let (img, a) = p.render_with_area(600, 400);
    assert_on_diagonal(&img, a.unwrap(), BLUE, 2.0);
    // on a linear y axis the exponential is not a straight line
    let p = plot(vec![series((0..=30).map(|i| (i as f64, 10f64.powf(i as f64 / 10.0))).collect(), RED)]);
    let (img, a) = p.render_with_area(600, 400);
    let a = a.unwrap();
    let mid = pixels_of(&img, RED).into_iter().filter(|p| p.0 == (a.left + a.right) / 2).map(|p| p.1).min().unwrap();
    assert!(mid > a.bottom - (a.bottom - a.top) / 4, "the linear-axis curve should stay low at the middle");
}

#[test]
fn nan_points_are_skipped() {
    let mut pts: Vec<(f64, f64)> = (0..=40).map(|i| (i as f64 / 40.0, i as f64 / 40.0)).collect();
    pts[10].1 = f64::NAN;
    pts[20].0 = f64::INFINITY;
    pts[30].1 = f64::NEG_INFINITY;
    pts.push((f64::NAN, f64::NAN));
    let (img, a) = plot(vec![series(pts, RED)]).render_with_area(500, 400);
    let a = a.unwrap();
    let px = pixels_of(&img, RED);
    assert!(px.len() > 200);
    for &(x, y) in &px {
        let (w, h) = ((a.right - a.left) as f64, (a.bottom - a.top) as f64);
        let expect = a.bottom as f64 - (x - a.left) as f64 / w * h;
        assert!((y as f64 - expect).abs() * w / w.hypot(h) <= 2.0, "({x}, {y})");
    }
    // the line breaks at a skipped point: around x = 0.5 (index 20) no ink
    let gap_x = a.left + (a.right - a.left) / 2;
    assert!(!px.iter().any(|p| p.0 == gap_x), "the line should break at the inf point");
    let all_nan = plot(vec![series(vec![(f64::NAN, 1.0), (2.0, f64::NAN)], RED)]).render(300, 200);
    assert!(bbox(&all_nan, RED).is_none());
}

#[test]
fn empty_and_constant_series_render() {
    for p in [
        plot(vec![]),
        plot(vec![series(vec![], RED)]),
        LinePlot::default(),
        LinePlot { log_x: true, log_y: true, ..plot(vec![]) },
    ] {
        let (img, a) = p.render_with_area(320, 240);
        assert_eq!(img.dimensions(), (320, 240));
        let a = a.unwrap();
        assert_eq!(img.get_pixel(a.right, a.top).0, [0, 0, 0]);
        assert!(bbox(&img, RED).is_none());
    }
    // constant y: a horizontal line through the middle of the box
    let (img, a) = plot(vec![series(vec![(0.0, 5.0), (1.0, 5.0), (2.0, 5.0)], RED)]).render_with_area(400, 300);
    let a = a.unwrap();
    let (x0, y0, x1, y1) = bbox(&img, RED).unwrap();
    let mid = (a.top + a.bottom) / 2;
    assert!(y0 + 2 >= mid && y1 <= mid + 2 && x0 <= a.left + 1 && x1 + 1 >= a.right, "{:?} in {a:?}", (x0, y0, x1, y1));
    // one point: a dot in the middle
    let (img, a) = plot(vec![series(vec![(3.0, 3.0)], RED)]).render_with_area(400, 300);
    let a = a.unwrap();
    let (x0, y0, x1, y1) = bbox(&img, RED).expect("a single point should be drawn");
    assert!(x1 - x0 <= 3 && y1 - y0 <= 3);
    assert!(
        (x0 as i64 - ((a.left + a.right) / 2) as i64).abs() <= 2
            && (y0 as i64 - ((a.top + a.bottom) / 2) as i64).abs() <= 2
    );
}

#[test]
fn legend_shows_every_series() {
    // a lone dot at the top-left sets the y range to 0..1 and keeps the top-right free
    let s1 = Series { name: "train".into(), ..series(vec![(0.0, 0.0), (1.0, 0.0), (f64::NAN, 0.0), (0.0, 1.0)], RED) };
    let s2 = Series { name: "val".into(), markers: true, ..series(vec![(0.0, 0.1), (1.0, 0.1)], BLUE) };
    let (img, a) = plot(vec![s1.clone(), s2]).render_with_area(600, 400);
    let a = a.unwrap();
    // both curves lie in the bottom part; their colours in the top-right quarter are the legend's
    for c in [RED, BLUE] {
        let n = pixels_of(&img, c)
            .into_iter()
            .filter(|p| p.1 < (a.top + a.bottom) / 2 && p.0 > (a.left + a.right) / 2)
            .count();
        assert!(n >= 20, "legend swatch of {c:?}: {n} pixels");
    }
    let (img, a) = plot(vec![Series { name: String::new(), ..s1 }]).render_with_area(600, 400);
    let a = a.unwrap();
    let top_right = |p: &&(u32, u32)| p.1 < (a.top + a.bottom) / 2 && p.0 > (a.left + a.right) / 2;
    assert!(!pixels_of(&img, RED).iter().any(|p| top_right(&p)), "no legend expected");
}

#[test]
fn tiny_and_huge_inputs_do_not_panic() {
    let p = LinePlot {
        title: "a very long title that does not fit".into(),
        series: vec![
            series(vec![(0.0, 1e300), (1.0, -1e300), (f64::MAX, f64::MIN), (f64::MIN_POSITIVE, 1.0)], RED),
            series(vec![(1e-320, 1e-320), (1e-310, 1e-300)], BLUE),
        ],
        ..plot(vec![])
    };
    for (w, h) in [(0, 0), (1, 1), (30, 20), (2, 500), (700, 3)] {
        assert_eq!(p.render(w, h).dimensions(), (w, h));
        assert_eq!(LinePlot { log_x: true, log_y: true, ..p.clone() }.render(w, h).dimensions(), (w, h));
    }
    assert!(p.render_with_area(20, 20).1.is_none());
    let big = p.render(900, 700);
    assert!(bbox(&big, RED).is_some() || bbox(&big, BLUE).is_some());
    assert_eq!(default_palette().len(), 8);
    assert!(default_palette().iter().all(|c| *c != [255; 3] && *c != [0; 3]));
}

#[test]
fn image_grid_dimensions_and_placement() {
    let t = |w, h, v: u8| RgbImage::from_pixel(w, h, Rgb([v, 0, 0]));
    let rows = vec![vec![t(4, 3, 10), t(2, 5, 20)], vec![t(3, 2, 30)], vec![]];
    let g = image_grid(&rows, &["in", "out", "longer label"], 2);
    let col_w = [8.max(text_width("in", 1)), 4.max(text_width("out", 1)), text_width("longer label", 1)];
    let row_h = [10, 4, 0];
    let header = text_height(1) + GRID_GAP;
    let w = GRID_GAP + col_w.iter().map(|c| c + GRID_GAP).sum::<u32>();
    let h = GRID_GAP + header + row_h.iter().map(|r| r + GRID_GAP).sum::<u32>();
    assert_eq!(g.dimensions(), (w, h));
    let y0 = GRID_GAP + header;
    let x1 = GRID_GAP + col_w[0] + GRID_GAP;
    // tile (0, 0) is 8x6 after 2x upscaling, at the top-left of its cell
    assert_eq!(g.get_pixel(GRID_GAP, y0).0, [10, 0, 0]);
    assert_eq!(g.get_pixel(GRID_GAP + 7, y0 + 5).0, [10, 0, 0]);
    assert_eq!(g.get_pixel(GRID_GAP + 8, y0).0, GRID_BACKGROUND);
    assert_eq!(g.get_pixel(GRID_GAP, y0 + 6).0, GRID_BACKGROUND);
    assert_eq!(g.get_pixel(x1 + 3, y0 + 9).0, [20, 0, 0]);
    assert_eq!(g.get_pixel(GRID_GAP + 5, y0 + row_h[0] + GRID_GAP + 3).0, [30, 0, 0]);
    assert!(bbox(&g, [255; 3]).is_some_and(|b| b.3 < y0), "labels are white, in the header");
    // nearest-neighbour: a 2x1 tile scaled by 3
    let mut tile = RgbImage::new(2, 1);
    tile.put_pixel(1, 0, Rgb([9, 9, 9]));
    let g = image_grid(&[vec![tile]], &[], 3);
    assert_eq!(g.dimensions(), (GRID_GAP * 2 + 6, GRID_GAP * 2 + 3));
    let row: Vec<u8> = (0..6).map(|x| g.get_pixel(GRID_GAP + x, GRID_GAP + 2).0[0]).collect();
    assert_eq!(row, [0, 0, 0, 9, 9, 9]);
    assert_eq!(image_grid(&[], &[], 0).dimensions(), (GRID_GAP, GRID_GAP));
}

#[test]
fn normalised_tile_round_trip() {
    let (h, w) = (2, 3);
    let mean = [0.485f32, 0.456, 0.406];
    let std = [0.229f32, 0.224, 0.225];
    // pixel 0: normalised 0 -> mean; pixel 1: from known RGB; pixel 2: far out of range -> clamped
    let rgb1 = [10u8, 128, 250];
    let mut data = vec![0.0f32; 3 * h * w];
    for c in 0..3 {
        data[c * h * w + 1] = (rgb1[c] as f32 / 255.0 - mean[c]) / std[c];
        data[c * h * w + 2] = if c == 0 { 100.0 } else { -100.0 };
        data[c * h * w + 3] = f32::NAN;
    }
    let img = tile_from_normalised_chw(&data, 3, h, w).unwrap();
    assert_eq!(img.dimensions(), (w as u32, h as u32));
    assert_eq!(img.get_pixel(0, 0).0, [124, 116, 104]); // round(mean * 255)
    assert_eq!(img.get_pixel(1, 0).0, rgb1);
    assert_eq!(img.get_pixel(2, 0).0, [255, 0, 0]);
    assert_eq!(img.get_pixel(0, 1).0, [0, 0, 0]);
    // channel-major: changing channel 2 of pixel (x 2, y 1) only touches its blue
    data[2 * h * w + 5] = 1.0;
    assert_eq!(tile_from_normalised_chw(&data, 3, h, w).unwrap().get_pixel(2, 1).0, [124, 116, 161]);
    assert!(matches!(tile_from_normalised_chw(&data, 1, h, w * 3), Err(PlotError::Input(_))));
    assert!(tile_from_normalised_chw(&data[1..], 3, h, w).unwrap_err().to_string().contains("17 values"));
    assert!(tile_from_normalised_chw(&data, 3, usize::MAX, 2).is_err());
}

#[test]
fn gray_tile_maps_range() {
    let data = [0.0f32, 0.5, 1.0, 2.0, -1.0, f32::NAN];
    let img = tile_from_gray(&data, 2, 3, 0.0, 2.0).unwrap();
    assert_eq!(img.dimensions(), (3, 2));
    let v: Vec<[u8; 3]> = img.pixels().map(|p| p.0).collect();
    assert_eq!(v, [[0; 3], [64; 3], [128; 3], [255; 3], [0; 3], [0; 3]]);
    assert!(tile_from_gray(&data, 3, 3, 0.0, 1.0).is_err());
    assert!(tile_from_gray(&data, 2, 3, 1.0, 1.0).is_err());
    assert!(tile_from_gray(&data, 2, 3, 0.0, f32::NAN).is_err());
}

#[test]
fn save_png_round_trip_leaves_no_tmp() {
    let d = tmp_dir("save");
    let img = plot(vec![series(vec![(0.0, 1.0), (1.0, 3.0)], RED)]).render(200, 150);
    let path = d.join("loss.png");
    save_png(&img, &path).unwrap();
    assert_eq!(image::open(&path).unwrap().to_rgb8(), img);
    // overwrite in place
    let other = RgbImage::from_pixel(5, 4, Rgb([1, 2, 3]));
    save_png(&other, &path).unwrap();
    assert_eq!(image::open(&path).unwrap().to_rgb8(), other);
    let names: Vec<String> =
        std::fs::read_dir(&d).unwrap().map(|e| e.unwrap().file_name().to_string_lossy().into()).collect();
    assert_eq!(names, ["loss.png"]);
    std::fs::remove_dir_all(&d).unwrap();
}

#[test]
fn save_png_errors_name_the_file() {
    let d = tmp_dir("save-err");
    let path = d.join("missing").join("dir").join("x.png");
    let e = save_png(&RgbImage::new(3, 3), &path).unwrap_err();
    assert!(matches!(e, PlotError::File { .. }));
    assert!(e.to_string().contains(&path.display().to_string()), "{e}");
    assert!(!path.exists() && !d.join("missing").exists());
    // a directory in the way of the target
    let blocked = d.join("blocked.png");
    std::fs::create_dir(&blocked).unwrap();
    let e = save_png(&RgbImage::new(3, 3), &blocked).unwrap_err();
    assert!(e.to_string().contains("blocked.png"), "{e}");
    let left: Vec<String> =
        std::fs::read_dir(&d).unwrap().map(|e| e.unwrap().file_name().to_string_lossy().into_owned()).collect();
    assert_eq!(left, vec!["blocked.png".to_string()], "no temporary file is left");
    assert!(save_png(&RgbImage::new(3, 3), std::path::Path::new("/")).is_err());
    std::fs::remove_dir_all(&d).unwrap();
}

#[test]
fn csv_plots_name_the_line_and_column_of_a_bad_cell() {
    // What cannot be drawn is counted, per column and reason; a text column
    // that is not plotted is not read.
    let text = "name,steps,loss\nrun,0,1.0\nrun,10,nan\nrun,20,1e39\nrun,30,inf\nrun,40,0.5\n";
    let c = csv_plot("t.csv", text, "steps", &["loss".into()], true).unwrap();
    assert_eq!(
        c.dropped,
        vec!["column 'loss': 4 of 5 points not drawn: 1 beyond the range of f32, 2 not finite (nan or inf), 1 x <= \
             0 on the log x axis"
            .to_string()]
    );
    assert_eq!(c.plot.series[0].points[4], (40.0, 0.5));
    let text = "steps,a,b\n1000,3.5,\n3000,2.5,7\n";
    let c = csv_plot("t.csv", text, "steps", &["a".into(), "b".into()], true).unwrap();
    assert_eq!(c.dropped, vec!["column 'b': 1 of 2 points not drawn: 1 empty cells (gaps)".to_string()]);
    let p = c.plot;
    assert_eq!(p.series.len(), 2);
    assert_eq!(p.series[0].points, vec![(1000.0, 3.5), (3000.0, 2.5)]);
    assert!(p.series[1].points[0].1.is_nan(), "an empty cell is a missing point");
    assert!(p.log_x);
    let img = p.render(300, 200);
    assert_eq!((img.width(), img.height()), (300, 200));
    for (text, x, want) in [
        ("steps,a\n1,x\n", "steps", "line 2, column 'a': 'x' is not a number"),
        ("steps,a\n1,2,3\n", "steps", "line 2: 3 cells"),
        ("steps,a\n1,2\n", "step", "no column 'step' (columns: steps, a)"),
        ("", "steps", "empty"),
        ("steps,a\n", "steps", "no rows below the header"),
        ("steps,a\n0,1\n-1,2\n", "steps", "nothing to draw: column 'a': 2 of 2 points not drawn: 2 x <= 0"),
    ] {
        let log = text.starts_with("steps,a\n0");
        let e = csv_plot("t.csv", text, x, &["a".into()], log).unwrap_err().to_string();
        assert!(e.contains("t.csv") && e.contains(want), "{e}");
    }
}

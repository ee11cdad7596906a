//! Dependency-free raster plotting for the training and pose jobs: a built-in
//! 5x8 bitmap font, line plots with linear or log axes (loss curves,
//! error-vs-number-of-labels curves), sheets of image tiles (inputs, outputs,
//! error maps) and an atomic PNG writer.
//!
//! Everything draws into an [`image::RgbImage`]. Nothing here panics on bad
//! data: plots skip NaN / inf points (and non-positive ones on log axes) and
//! pad empty or constant ranges; tile constructors and [`save_png`] return a
//! [`PlotError`].

use std::io::Write;
use std::path::Path;

use image::{Rgb, RgbImage};

/// Errors of the tile constructors and of [`save_png`].
#[derive(Debug, thiserror::Error)]
pub enum PlotError {
    /// Encoding or writing a file failed; `path` is the file asked for.
    #[error("{path}: {message}")]
    File { path: String, message: String },
    /// Data whose length, shape or value range does not fit the call.
    #[error("plot input: {0}")]
    Input(String),
}

pub type Result<T> = std::result::Result<T, PlotError>;

// ---------------------------------------------------------------- font

/// Glyph width in font pixels; a character advances `GLYPH_W + 1`.
pub const GLYPH_W: u32 = 5;
/// Glyph cell height in font pixels: 7 rows above the baseline, 1 descender row.
pub const GLYPH_H: u32 = 8;

/// ASCII 32..=126, five columns each, bit 0 = top row.
#[rustfmt::skip]
const FONT: [[u8; 5]; 95] = [
    [0x00, 0x00, 0x00, 0x00, 0x00], [0x00, 0x00, 0x5F, 0x00, 0x00], [0x00, 0x07, 0x00, 0x07, 0x00], // ' ' ! "
    [0x14, 0x7F, 0x14, 0x7F, 0x14], [0x24, 0x2A, 0x7F, 0x2A, 0x12], [0x23, 0x13, 0x08, 0x64, 0x62], // # $ %
    [0x36, 0x49, 0x56, 0x20, 0x50], [0x00, 0x00, 0x07, 0x00, 0x00], [0x00, 0x1C, 0x22, 0x41, 0x00], // & ' (
    [0x00, 0x41, 0x22, 0x1C, 0x00], [0x2A, 0x1C, 0x7F, 0x1C, 0x2A], [0x08, 0x08, 0x3E, 0x08, 0x08], // ) * +
    [0x00, 0x80, 0x60, 0x00, 0x00], [0x08, 0x08, 0x08, 0x08, 0x08], [0x00, 0x60, 0x60, 0x00, 0x00], // , - .
    [0x20, 0x10, 0x08, 0x04, 0x02], [0x3E, 0x51, 0x49, 0x45, 0x3E], [0x00, 0x42, 0x7F, 0x40, 0x00], // / 0 1
    [0x62, 0x51, 0x49, 0x49, 0x46], [0x22, 0x41, 0x49, 0x49, 0x36], [0x18, 0x14, 0x12, 0x7F, 0x10], // 2 3 4
    [0x27, 0x45, 0x45, 0x45, 0x39], [0x3C, 0x4A, 0x49, 0x49, 0x30], [0x01, 0x71, 0x09, 0x05, 0x03], // 5 6 7
    [0x36, 0x49, 0x49, 0x49, 0x36], [0x06, 0x49, 0x49, 0x29, 0x1E], [0x00, 0x36, 0x36, 0x00, 0x00], // 8 9 :
    [0x00, 0x56, 0x36, 0x00, 0x00], [0x08, 0x14, 0x22, 0x41, 0x00], [0x14, 0x14, 0x14, 0x14, 0x14], // ; < =
    [0x00, 0x41, 0x22, 0x14, 0x08], [0x02, 0x01, 0x51, 0x09, 0x06], [0x3E, 0x41, 0x5D, 0x55, 0x1E], // > ? @
    [0x7E, 0x11, 0x11, 0x11, 0x7E], [0x7F, 0x49, 0x49, 0x49, 0x36], [0x3E, 0x41, 0x41, 0x41, 0x22], // A B C
    [0x7F, 0x41, 0x41, 0x22, 0x1C], [0x7F, 0x49, 0x49, 0x49, 0x41], [0x7F, 0x09, 0x09, 0x09, 0x01], // D E F
    [0x3E, 0x41, 0x49, 0x49, 0x7A], [0x7F, 0x08, 0x08, 0x08, 0x7F], [0x00, 0x41, 0x7F, 0x41, 0x00], // G H I
    [0x20, 0x40, 0x41, 0x3F, 0x01], [0x7F, 0x08, 0x14, 0x22, 0x41], [0x7F, 0x40, 0x40, 0x40, 0x40], // J K L
    [0x7F, 0x02, 0x0C, 0x02, 0x7F], [0x7F, 0x04, 0x08, 0x10, 0x7F], [0x3E, 0x41, 0x41, 0x41, 0x3E], // M N O
    [0x7F, 0x09, 0x09, 0x09, 0x06], [0x3E, 0x41, 0x51, 0x21, 0x5E], [0x7F, 0x09, 0x19, 0x29, 0x46], // P Q R
    [0x46, 0x49, 0x49, 0x49, 0x31], [0x01, 0x01, 0x7F, 0x01, 0x01], [0x3F, 0x40, 0x40, 0x40, 0x3F], // S T U
    [0x1F, 0x20, 0x40, 0x20, 0x1F], [0x3F, 0x40, 0x38, 0x40, 0x3F], [0x63, 0x14, 0x08, 0x14, 0x63], // V W X
    [0x07, 0x08, 0x70, 0x08, 0x07], [0x61, 0x51, 0x49, 0x45, 0x43], [0x00, 0x7F, 0x41, 0x41, 0x00], // Y Z [
    [0x02, 0x04, 0x08, 0x10, 0x20], [0x00, 0x41, 0x41, 0x7F, 0x00], [0x04, 0x02, 0x01, 0x02, 0x04], // \ ] ^
    [0x80, 0x80, 0x80, 0x80, 0x80], [0x00, 0x01, 0x02, 0x04, 0x00], [0x20, 0x54, 0x54, 0x54, 0x78], // _ ` a
    [0x7F, 0x48, 0x44, 0x44, 0x38], [0x38, 0x44, 0x44, 0x44, 0x20], [0x38, 0x44, 0x44, 0x48, 0x7F], // b c d
    [0x38, 0x54, 0x54, 0x54, 0x18], [0x08, 0x7E, 0x09, 0x01, 0x02], [0x18, 0xA4, 0xA4, 0xA4, 0x7C], // e f g
    [0x7F, 0x08, 0x04, 0x04, 0x78], [0x00, 0x44, 0x7D, 0x40, 0x00], [0x40, 0x80, 0x84, 0x7D, 0x00], // h i j
    [0x7F, 0x10, 0x28, 0x44, 0x00], [0x00, 0x41, 0x7F, 0x40, 0x00], [0x7C, 0x04, 0x18, 0x04, 0x78], // k l m
    [0x7C, 0x08, 0x04, 0x04, 0x78], [0x38, 0x44, 0x44, 0x44, 0x38], [0xFC, 0x24, 0x24, 0x24, 0x18], // n o p
    [0x18, 0x24, 0x24, 0x24, 0xFC], [0x7C, 0x08, 0x04, 0x04, 0x08], [0x48, 0x54, 0x54, 0x54, 0x20], // q r s
    [0x04, 0x3F, 0x44, 0x40, 0x20], [0x3C, 0x40, 0x40, 0x20, 0x7C], [0x1C, 0x20, 0x40, 0x20, 0x1C], // t u v
    [0x3C, 0x40, 0x30, 0x40, 0x3C], [0x44, 0x28, 0x10, 0x28, 0x44], [0x1C, 0xA0, 0xA0, 0xA0, 0x7C], // w x y
    [0x44, 0x64, 0x54, 0x4C, 0x44], [0x00, 0x08, 0x36, 0x41, 0x00], [0x00, 0x00, 0x7F, 0x00, 0x00], // z { |
    [0x00, 0x41, 0x36, 0x08, 0x00], [0x08, 0x04, 0x08, 0x10, 0x08], // } ~
];

/// Width in pixels of `text` drawn at `scale` (0 counts as 1): `chars * 6 - 1`
/// font pixels, times `scale`; 0 for the empty string. Ink of the first and last
/// glyph may touch both ends of this box.
pub fn text_width(text: &str, scale: u32) -> u32 {
    let n = u32::try_from(text.chars().count()).unwrap_or(u32::MAX);
    n.saturating_mul(GLYPH_W + 1).saturating_sub(1).saturating_mul(scale.max(1))
}

/// Height in pixels of a line of text at `scale` (0 counts as 1): `GLYPH_H * scale`.
pub fn text_height(scale: u32) -> u32 {
    GLYPH_H.saturating_mul(scale.max(1))
}

/// Calls `f(u, v, s)` for every ink block of `text` laid out horizontally from
/// (0, 0); `s` is the block size. Characters outside ASCII 32..=126 draw as '?'.
fn text_ink(text: &str, scale: u32, mut f: impl FnMut(i64, i64, i64)) {
    let s = i64::from(scale.max(1));
    for (i, c) in text.chars().enumerate() {
        let code = c as usize;
        let glyph = &FONT[if (32..127).contains(&code) { code - 32 } else { '?' as usize - 32 }];
        for (col, bits) in glyph.iter().enumerate() {
            for row in 0..GLYPH_H as i64 {
                if bits >> row & 1 == 1 {
                    f((i as i64 * (GLYPH_W as i64 + 1) + col as i64) * s, row * s, s);
                }
            }
        }
    }
}

/// Fills the rectangle `[x, x + w) x [y, y + h)`, clipped to the image.
fn fill_rect(img: &mut RgbImage, x: i64, y: i64, w: i64, h: i64, color: [u8; 3]) {
    let (x0, y0) = (x.max(0), y.max(0));
    let (x1, y1) = (x.saturating_add(w).min(img.width() as i64), y.saturating_add(h).min(img.height() as i64));
    for yy in y0..y1 {
        for xx in x0..x1 {
            img.put_pixel(xx as u32, yy as u32, Rgb(color));
        }
    }
}

/// Draws `text` with its top-left corner at (`x`, `y`); the box is
/// [`text_width`] x [`text_height`]. Clipped to the image; `scale` 0 counts as 1.
pub fn draw_text(img: &mut RgbImage, x: i32, y: i32, text: &str, color: [u8; 3], scale: u32) {
    text_ink(text, scale, |u, v, s| fill_rect(img, x as i64 + u, y as i64 + v, s, s, color));
}

/// Draws `text` rotated 90 degrees counter-clockwise (reading bottom to top)
/// with the top-left corner of its box at (`x`, `y`); the box is
/// [`text_height`] wide and [`text_width`] tall.
pub fn draw_text_vertical(img: &mut RgbImage, x: i32, y: i32, text: &str, color: [u8; 3], scale: u32) {
    let tw = text_width(text, scale) as i64;
    text_ink(text, scale, |u, v, s| fill_rect(img, x as i64 + v, y as i64 + tw - u - s, s, s, color));
}

// ---------------------------------------------------------------- ticks

/// An axis range and its labelled ticks, in data units.
#[derive(Clone, Debug, PartialEq)]
pub struct Ticks {
    pub lo: f64,
    pub hi: f64,
    /// (value, label), ascending; every value lies in `lo..=hi`.
    pub ticks: Vec<(f64, String)>,
}

/// Shortest decimal or `1.5e-5`-style label for a multiple of `step`.
fn tick_label(v: f64, step: f64, big: f64) -> String {
    let v = if v.abs() < step * 1e-6 { 0.0 } else { v };
    let step_exp = step.log10().floor() as i32;
    if v != 0.0 && (big >= 1e6 || step < 1e-4) {
        let digits = (v.abs().log10().floor() as i32 - step_exp).clamp(0, 15) as usize;
        let s = format!("{v:.digits$e}");
        let (mant, exp) = s.split_once('e').unwrap_or((&s, "0"));
        let mant = if mant.contains('.') { mant.trim_end_matches('0').trim_end_matches('.') } else { mant };
        format!("{mant}e{exp}")
    } else {
        format!("{v:.*}", (-step_exp).max(0) as usize)
    }
}

/// 10^e, correctly rounded.
fn pow10(e: i32) -> f64 {
    format!("1e{e}").parse().unwrap_or(1.0)
}

/// "Nice" ticks for the data range `lo..=hi`: about five at 1, 2 or 5 times a
/// power of ten, with the range widened to the outer ticks. On log axes the
/// ticks are decades (every k-th for more than eight), labelled `0.001` ..
/// `10000` or `1e-5`, `1e6`. Degenerate input is repaired: a constant range is
/// padded (by 10% of the value, or 1 around 0; by a decade each side on log
/// axes), a non-finite or reversed range (or non-positive on log axes) becomes
/// 0..1 (1..10), and values are clamped to |v| <= 1e100 (1e-300..1e300 on log).
pub fn ticks(lo: f64, hi: f64, log: bool) -> Ticks {
    if log {
        let ok = lo.is_finite() && hi.is_finite() && lo > 0.0 && hi >= lo;
        let (lo, hi) = if ok { (lo.clamp(1e-300, 1e300), hi.clamp(1e-300, 1e300)) } else { (1.0, 10.0) };
        let (mut e0, mut e1) = ((lo.log10() + 1e-9).floor() as i32, (hi.log10() - 1e-9).ceil() as i32);
        if e1 <= e0 {
            (e0, e1) = (e0 - 1, e1.max(e0) + 1);
        }
        let k = ((e1 - e0 + 7) / 8).max(1);
        let (e0, e1) = ((e0.div_euclid(k) * k).max(-307), (-(-e1).div_euclid(k) * k).min(308));
        let label = |e: i32| match e {
            0..=4 => format!("{}", 10i64.pow(e as u32)),
            -3..=-1 => format!("{:.*}", (-e) as usize, pow10(e)),
            _ => format!("1e{e}"),
        };
        let ticks = (e0..=e1).filter(|e| e.rem_euclid(k) == 0).map(|e| (pow10(e), label(e))).collect();
        return Ticks { lo: pow10(e0), hi: pow10(e1), ticks };
    }
    let ok = lo.is_finite() && hi.is_finite() && hi >= lo;
    let (mut lo, mut hi) = if ok { (lo.clamp(-1e100, 1e100), hi.clamp(-1e100, 1e100)) } else { (0.0, 1.0) };
    let mid = 0.5 * (lo + hi);
    if hi - lo <= 1e-9 * lo.abs().max(hi.abs()) + 1e-300 {
        let pad = if mid == 0.0 { 1.0 } else { 0.1 * mid.abs() };
        (lo, hi) = (mid - pad, mid + pad);
    }
    let raw = (hi - lo) / 4.0;
    let mag = 10f64.powf(raw.log10().floor());
    let step =
        mag * [1.0, 2.0, 5.0, 10.0][[1.5, 3.0, 7.0, f64::INFINITY].iter().position(|&t| raw / mag < t).unwrap_or(3)];
    let (a, b) = ((lo / step + 1e-9).floor() as i64, (hi / step - 1e-9).ceil() as i64);
    let big = (a as f64 * step).abs().max((b as f64 * step).abs());
    let ticks = (a..=b.min(a + 40)).map(|i| (i as f64 * step, tick_label(i as f64 * step, step, big))).collect();
    Ticks { lo: a as f64 * step, hi: b as f64 * step, ticks }
}

// ---------------------------------------------------------------- line plots

/// Eight distinguishable colours (matplotlib's "tab10" minus grey and olive).
#[rustfmt::skip]
pub fn default_palette() -> [[u8; 3]; 8] {
    [[31, 119, 180], [255, 127, 14], [44, 160, 44], [214, 39, 40], [148, 103, 189], [140, 86, 75], [227, 119, 194], [23, 190, 207]]
}

/// One curve: `points` are (x, y) in data units, joined in order. A NaN / inf
/// point (or a non-positive one on a log axis) is skipped and breaks the line;
/// a point with no valid neighbour is drawn as a dot.
#[derive(Clone, Debug, Default)]
pub struct Series {
    pub name: String,
    pub points: Vec<(f64, f64)>,
    pub color: [u8; 3],
    /// Draw a 5x5 square at every point as well.
    pub markers: bool,
}

/// A line plot: title on top, x label below, y label vertical on the left,
/// legend top-right (when there is more than one series or a named one).
#[derive(Clone, Debug, Default)]
pub struct LinePlot {
    pub title: String,
    pub x_label: String,
    pub y_label: String,
    pub log_x: bool,
    pub log_y: bool,
    pub series: Vec<Series>,
}

/// The axes box of a rendered plot, in pixels: data range corners map to
/// (`left`, `bottom`) and (`right`, `top`); the box lines lie on these coordinates.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct PlotArea {
    pub left: u32,
    pub top: u32,
    pub right: u32,
    pub bottom: u32,
}

impl PlotArea {
    /// The whole of `img`.
    pub fn whole(img: &RgbImage) -> Self {
        PlotArea { left: 0, top: 0, right: img.width().saturating_sub(1), bottom: img.height().saturating_sub(1) }
    }
}

const GRID: [u8; 3] = [228, 228, 228];
const BLACK: [u8; 3] = [0, 0, 0];
const WHITE: [u8; 3] = [255, 255, 255];

/// Fills a square of side `s` centred on (x, y), clipped to `clip` (inclusive).
pub fn dot(img: &mut RgbImage, x: f64, y: f64, s: i64, color: [u8; 3], clip: PlotArea) {
    let half = (s - 1) as f64 / 2.0;
    let (x0, y0) = ((x - half).round() as i64, (y - half).round() as i64);
    let (x1, y1) = ((x0 + s).min(clip.right as i64 + 1), (y0 + s).min(clip.bottom as i64 + 1));
    let (x0, y0) = (x0.max(clip.left as i64), y0.max(clip.top as i64));
    fill_rect(img, x0, y0, x1 - x0, y1 - y0, color);
}

/// Draws a 2 px line from `a` to `b`, clipped (Liang-Barsky) to `clip`.
pub fn line(img: &mut RgbImage, a: (f64, f64), b: (f64, f64), color: [u8; 3], clip: PlotArea) {
    let (dx, dy) = (b.0 - a.0, b.1 - a.1);
    let (mut t0, mut t1) = (0.0f64, 1.0f64);
    let (l, r, t, btm) = (clip.left as f64, clip.right as f64, clip.top as f64, clip.bottom as f64);
    for (p, q) in [(-dx, a.0 - l), (dx, r - a.0), (-dy, a.1 - t), (dy, btm - a.1)] {
        if p == 0.0 && q < 0.0 {
            return;
        } else if p < 0.0 {
            t0 = t0.max(q / p);
        } else if p > 0.0 {
            t1 = t1.min(q / p);
        }
    }
    if t0 > t1 {
        return;
    }
    let n = ((t1 - t0) * dx.abs().max(dy.abs())).ceil().max(1.0) as i64;
    for i in 0..=n {
        let f = t0 + (t1 - t0) * i as f64 / n as f64;
        dot(img, a.0 + f * dx, a.1 + f * dy, 2, color, clip);
    }
}

impl LinePlot {
    /// Renders at `width` x `height` (each clamped to 16384); see [`Self::render_with_area`].
    pub fn render(&self, width: u32, height: u32) -> RgbImage {
        self.render_with_area(width, height).0
    }

    /// Renders on white and returns the axes box too (`None` when the image is
    /// too small for one; then only what fits of the title is drawn). Text
    /// scale is `min(width, height) / 400`, at least 1.
    pub fn render_with_area(&self, width: u32, height: u32) -> (RgbImage, Option<PlotArea>) {
        let (w, h) = (width.min(16384), height.min(16384));
        let mut img = RgbImage::from_pixel(w, h, Rgb(WHITE));
        let ts = (w.min(h) / 400).clamp(1, 4);
        let (th, pad) = (text_height(ts) as i64, 6 * ts as i64);
        let (w, h) = (w as i64, h as i64);
        let valid = |v: f64, log: bool| v.is_finite() && (!log || v > 0.0);
        let pts =
            || self.series.iter().flat_map(|s| &s.points).filter(|p| valid(p.0, self.log_x) && valid(p.1, self.log_y));
        let range = |f: fn(&(f64, f64)) -> f64| {
            pts().map(f).fold((f64::INFINITY, f64::NEG_INFINITY), |r, v| (r.0.min(v), r.1.max(v)))
        };
        let ((xa, xb), (ya, yb)) = (range(|p| p.0), range(|p| p.1));
        let (xt, yt) = (ticks(xa, xb, self.log_x), ticks(ya, yb, self.log_y)); // no points: inf..-inf -> default
        let label_w = |t: &Ticks| t.ticks.iter().map(|(_, s)| text_width(s, ts)).max().unwrap_or(0) as i64;
        draw_text(&mut img, ((w - text_width(&self.title, ts) as i64) / 2) as i32, pad as i32, &self.title, BLACK, ts);
        let top = if self.title.is_empty() { pad + th / 2 } else { 2 * pad + th };
        let left = pad + if self.y_label.is_empty() { 0 } else { th + pad } + label_w(&yt) + 6;
        let bottom = h - (pad + th + 6 + if self.x_label.is_empty() { 0 } else { th + pad });
        let right = w - 1 - pad - label_w(&xt) / 2;
        if right - left < 8 || bottom - top < 8 {
            return (img, None);
        }
        let area = PlotArea { left: left as u32, top: top as u32, right: right as u32, bottom: bottom as u32 };
        let map = |v: f64, t: &Ticks, log: bool| {
            let (v, lo, hi) = if log { (v.log10(), t.lo.log10(), t.hi.log10()) } else { (v, t.lo, t.hi) };
            ((v - lo) / (hi - lo)).clamp(-4.0, 5.0)
        };
        let px = |x: f64| left as f64 + map(x, &xt, self.log_x) * (right - left) as f64;
        let py = |y: f64| bottom as f64 - map(y, &yt, self.log_y) * (bottom - top) as f64;
        for (v, s) in &xt.ticks {
            let x = px(*v).round() as i64;
            fill_rect(&mut img, x, top, 1, bottom - top, GRID);
            fill_rect(&mut img, x, bottom - 4, 1, 4, BLACK);
            let lw = text_width(s, ts) as i64;
            draw_text(&mut img, (x - lw / 2) as i32, (bottom + 5) as i32, s, BLACK, ts);
        }
        for (v, s) in &yt.ticks {
            let y = py(*v).round() as i64;
            fill_rect(&mut img, left, y, right - left, 1, GRID);
            fill_rect(&mut img, left + 1, y, 4, 1, BLACK);
            let lw = text_width(s, ts) as i64;
            draw_text(&mut img, (left - 5 - lw) as i32, (y - 7 * ts as i64 / 2) as i32, s, BLACK, ts);
        }
        for s in &self.series {
            let p: Vec<Option<(f64, f64)>> = s
                .points
                .iter()
                .map(|p| (valid(p.0, self.log_x) && valid(p.1, self.log_y)).then(|| (px(p.0), py(p.1))))
                .collect();
            for (i, q) in p.iter().enumerate() {
                let Some(q) = *q else { continue };
                let next = p.get(i + 1).copied().flatten();
                let lone = next.is_none() && (i == 0 || p[i - 1].is_none());
                if let Some(n) = next {
                    line(&mut img, q, n, s.color, area);
                }
                if s.markers || lone {
                    dot(&mut img, q.0, q.1, if s.markers { 5 } else { 3 }, s.color, area);
                }
            }
        }
        fill_rect(&mut img, left, top, right - left + 1, 1, BLACK);
        fill_rect(&mut img, left, bottom, right - left + 1, 1, BLACK);
        fill_rect(&mut img, left, top, 1, bottom - top + 1, BLACK);
        fill_rect(&mut img, right, top, 1, bottom - top + 1, BLACK);
        if !self.x_label.is_empty() {
            let (x, y) = ((left + right - text_width(&self.x_label, ts) as i64) / 2, bottom + 6 + th + pad);
            draw_text(&mut img, x as i32, y as i32, &self.x_label, BLACK, ts);
        }
        if !self.y_label.is_empty() {
            let lw = text_width(&self.y_label, ts) as i64;
            draw_text_vertical(&mut img, pad as i32, ((top + bottom - lw) / 2) as i32, &self.y_label, BLACK, ts);
        }
        if self.series.len() > 1 || self.series.iter().any(|s| !s.name.is_empty()) {
            let name =
                |(i, s): (usize, &Series)| if s.name.is_empty() { format!("series {}", i + 1) } else { s.name.clone() };
            let names: Vec<String> = self.series.iter().enumerate().map(name).collect();
            let (sw, row) = (20 * ts as i64, th + 4);
            let bw = sw + 3 * pad / 2 + names.iter().map(|n| text_width(n, ts)).max().unwrap_or(0) as i64 + pad / 2;
            let bh = row * names.len() as i64 + 4;
            let (bx, by) = ((right - 4 - bw).max(left + 1), top + 4);
            fill_rect(&mut img, bx, by, bw, bh, [160, 160, 160]);
            fill_rect(&mut img, bx + 1, by + 1, bw - 2, bh - 2, WHITE);
            for (i, (s, n)) in self.series.iter().zip(&names).enumerate() {
                let y = by + 2 + row * i as i64;
                fill_rect(&mut img, bx + pad / 2, y + th / 2 - 1, sw, 2, s.color);
                if s.markers {
                    fill_rect(&mut img, bx + pad / 2 + sw / 2 - 2, y + th / 2 - 2, 5, 5, s.color);
                }
                draw_text(&mut img, (bx + pad + sw) as i32, (y + 2) as i32, n, BLACK, ts);
            }
        }
        (img, Some(area))
    }
}

// ---------------------------------------------------------------- image sheets

/// Gap between tiles and around the sheet, in pixels.
pub const GRID_GAP: u32 = 2;
/// Colour of the gaps and of the label row of [`image_grid`]; labels are white.
pub const GRID_BACKGROUND: [u8; 3] = [64, 64, 64];

/// Composes rows of tiles into one sheet. `scale` (clamped to 1..=64) upscales
/// every tile by nearest neighbour. Column `j` is `col_w[j]` = the largest
/// scaled tile width in that column or `text_width(column_labels[j], 1)`,
/// whichever is larger; row `i` is `row_h[i]` = its largest scaled tile height.
/// Sheet size: width `GAP + sum(col_w[j] + GAP)`, height
/// `GAP + header + sum(row_h[i] + GAP)` with `header = text_height(1) + GAP`
/// when some label is non-empty, else 0 (GAP = [`GRID_GAP`]). Labels sit at the
/// top of their column (y = GAP); each tile at the top-left of its cell; missing
/// tiles and the rest of a cell stay [`GRID_BACKGROUND`].
pub fn image_grid(tiles: &[Vec<RgbImage>], column_labels: &[&str], scale: u32) -> RgbImage {
    let s = scale.clamp(1, 64);
    let ncols = tiles.iter().map(Vec::len).max().unwrap_or(0).max(column_labels.len());
    let col_w: Vec<u32> = (0..ncols)
        .map(|j| {
            let t = tiles.iter().filter_map(|r| r.get(j)).map(|t| t.width().saturating_mul(s)).max().unwrap_or(0);
            t.max(column_labels.get(j).map_or(0, |l| text_width(l, 1)))
        })
        .collect();
    let row_h: Vec<u32> =
        tiles.iter().map(|r| r.iter().map(|t| t.height().saturating_mul(s)).max().unwrap_or(0)).collect();
    let header = if column_labels.iter().any(|l| !l.is_empty()) { text_height(1) + GRID_GAP } else { 0 };
    let sum = |v: &[u32]| v.iter().fold(GRID_GAP, |a, &x| a.saturating_add(x).saturating_add(GRID_GAP));
    let mut img = RgbImage::from_pixel(sum(&col_w), sum(&row_h).saturating_add(header), Rgb(GRID_BACKGROUND));
    let col_x: Vec<u32> = col_w
        .iter()
        .scan(GRID_GAP, |x, &cw| Some(std::mem::replace(x, x.saturating_add(cw).saturating_add(GRID_GAP))))
        .collect();
    for (j, l) in column_labels.iter().enumerate() {
        draw_text(&mut img, col_x[j] as i32, GRID_GAP as i32, l, WHITE, 1);
    }
    let mut y = GRID_GAP + header;
    for (r, rh) in tiles.iter().zip(&row_h) {
        for (t, &x) in r.iter().zip(&col_x) {
            for (tx, ty, p) in t.enumerate_pixels() {
                let (s, x, y) = (s as i64, x as i64, y as i64);
                fill_rect(&mut img, x + tx as i64 * s, y + ty as i64 * s, s, s, p.0);
            }
        }
        y = y.saturating_add(*rh).saturating_add(GRID_GAP);
    }
    img
}

fn check_len(len: usize, dims: &[usize], what: &str) -> Result<(u32, u32)> {
    let n = dims.iter().try_fold(1usize, |a, &d| a.checked_mul(d));
    if n != Some(len) {
        return Err(PlotError::Input(format!("{what}: {len} values for shape {dims:?}")));
    }
    let (h, w) = (dims[dims.len() - 2], dims[dims.len() - 1]);
    match (u32::try_from(w), u32::try_from(h)) {
        (Ok(w), Ok(h)) => Ok((w, h)),
        _ => Err(PlotError::Input(format!("{what}: {h}x{w} is too large for an image"))),
    }
}

/// ImageNet channel means and standard deviations (RGB).
pub const IMAGENET_MEAN: [f32; 3] = [0.485, 0.456, 0.406];
pub const IMAGENET_STD: [f32; 3] = [0.229, 0.224, 0.225];

/// A network input `data` of shape `[c, h, w]` (channel-major, c = 3, RGB,
/// ImageNet-normalised) back to an RGB image: `round(clamp(v * std + mean, 0, 1) * 255)`
/// per channel; NaN becomes 0. Errors when c != 3 or `data.len() != c * h * w`.
pub fn tile_from_normalised_chw(data: &[f32], c: usize, h: usize, w: usize) -> Result<RgbImage> {
    if c != 3 {
        return Err(PlotError::Input(format!("normalised tile: {c} channels, expected 3")));
    }
    let (wu, hu) = check_len(data.len(), &[c, h, w], "normalised tile")?;
    let plane = h * w;
    Ok(RgbImage::from_fn(wu, hu, |x, y| {
        let i = y as usize * w + x as usize;
        Rgb(std::array::from_fn(|k| {
            ((data[k * plane + i] * IMAGENET_STD[k] + IMAGENET_MEAN[k]).clamp(0.0, 1.0) * 255.0).round() as u8
        }))
    }))
}

/// A single-channel map `data` of shape `[h, w]` (row-major, e.g. |error|) as a
/// grey image: `lo` -> 0, `hi` -> 255, linear between, clamped outside; NaN
/// becomes 0. Errors when `data.len() != h * w` or not `lo < hi` (both finite).
pub fn tile_from_gray(data: &[f32], h: usize, w: usize, lo: f32, hi: f32) -> Result<RgbImage> {
    if !(lo.is_finite() && hi.is_finite() && lo < hi) {
        return Err(PlotError::Input(format!("gray tile: range {lo}..{hi} is not a finite lo < hi")));
    }
    let (wu, hu) = check_len(data.len(), &[h, w], "gray tile")?;
    Ok(RgbImage::from_fn(wu, hu, |x, y| {
        let v = ((data[y as usize * w + x as usize] - lo) / (hi - lo)).clamp(0.0, 1.0);
        Rgb([(v * 255.0).round() as u8; 3])
    }))
}

// ---------------------------------------------------------------- files

/// Writes `img` as PNG to `path` atomically: encodes in memory, writes and
/// syncs a temporary file of its own in the same directory, then renames it
/// over `path` (the temporary file is removed on failure). Errors name `path`
/// and the fix.
/// `img` encoded as PNG (the bytes [`save_png`] writes).
pub fn png_bytes(img: &RgbImage) -> std::result::Result<Vec<u8>, String> {
    let mut buf = Vec::new();
    img.write_to(&mut std::io::Cursor::new(&mut buf), image::ImageFormat::Png)
        .map_err(|e| format!("encoding PNG: {e}"))?;
    Ok(buf)
}

pub fn save_png(img: &RgbImage, path: &Path) -> Result<()> {
    let err = |m: String| PlotError::File { path: path.display().to_string(), message: m };
    if path.file_name().is_none() {
        return Err(err("not a file path".into()));
    }
    let buf = png_bytes(img).map_err(err)?;
    let tmp = crate::files::temp_beside(path);
    let write = || -> std::io::Result<()> {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(&buf)?;
        f.sync_all()?;
        std::fs::rename(&tmp, path)
    };
    write().map_err(|e| {
        let _ = std::fs::remove_file(&tmp);
        err(format!("writing: {}", crate::files::io_message(&e, path)))
    })
}

/// A line plot of a CSV table and what it could not draw.
#[derive(Debug)]
pub struct CsvPlot {
    pub plot: LinePlot,
    /// One line per y column with points left out of the plot: how many and
    /// why (an empty cell; a value that is not finite or beyond f32; x <= 0 on
    /// a log x axis).
    pub dropped: Vec<String>,
}

/// Why a CSV cell is not drawn (None: it is).
fn undrawable(v: f64, is_x: bool, log_x: bool) -> Option<&'static str> {
    if v.is_nan() || v.is_infinite() {
        Some("not finite (nan or inf)")
    } else if v.abs() > f32::MAX as f64 {
        Some("beyond the range of f32")
    } else if is_x && log_x && v <= 0.0 {
        Some("x <= 0 on the log x axis")
    } else {
        None
    }
}

/// A line plot of columns of a CSV table (a header line of column names,
/// then rows of numbers; an empty cell is a missing point, a gap in its
/// line): `ys` against `x`, one series per column; columns not named are not
/// read. `name` names the table in errors, which say the line and the
/// column. Points that cannot be drawn are gaps, counted in
/// [`CsvPlot::dropped`]; a table with nothing to draw is an error.
pub fn csv_plot(name: &str, text: &str, x: &str, ys: &[String], log_x: bool) -> Result<CsvPlot> {
    let bad = |m: String| PlotError::Input(format!("{name}: {m}"));
    let mut lines = text.lines().filter(|l| !l.trim().is_empty());
    let header: Vec<&str> =
        lines.next().ok_or_else(|| bad("empty; expected a header line".into()))?.split(',').collect();
    let col = |c: &str| {
        header.iter().position(|h| h.trim() == c).ok_or_else(|| {
            bad(format!(
                "no column '{c}' (columns: {})",
                header.iter().map(|h| h.trim()).collect::<Vec<_>>().join(", ")
            ))
        })
    };
    if ys.is_empty() {
        return Err(bad("no y column given".into()));
    }
    let xi = col(x)?;
    let yi: Vec<usize> = ys.iter().map(|y| col(y)).collect::<Result<_>>()?;
    // The cells of the columns plotted, by column index (None: empty).
    let mut cols: std::collections::BTreeMap<usize, Vec<Option<f64>>> =
        std::iter::once(xi).chain(yi.iter().copied()).map(|c| (c, Vec::new())).collect();
    for (k, line) in lines.enumerate() {
        let cells: Vec<&str> = line.split(',').collect();
        if cells.len() != header.len() {
            return Err(bad(format!("line {}: {} cells, the header has {}", k + 2, cells.len(), header.len())));
        }
        for (&c, values) in cols.iter_mut() {
            let t = cells[c].trim();
            values.push(if t.is_empty() {
                None
            } else {
                Some(t.parse::<f64>().map_err(|_| {
                    bad(format!("line {}, column '{}': '{t}' is not a number", k + 2, header[c].trim()))
                })?)
            });
        }
    }
    let rows = cols[&xi].len();
    if rows == 0 {
        return Err(bad("no rows below the header: nothing to draw".into()));
    }
    let pal = default_palette();
    let (mut series, mut dropped, mut drawn) = (Vec::new(), Vec::new(), 0usize);
    for (k, (&c, y)) in yi.iter().zip(ys).enumerate() {
        let mut why: std::collections::BTreeMap<&str, usize> = Default::default();
        let mut points = Vec::with_capacity(rows);
        for (&xv, &yv) in cols[&xi].iter().zip(&cols[&c]) {
            let reason = match (xv, yv) {
                (Some(xv), Some(yv)) => undrawable(xv, true, log_x).or_else(|| undrawable(yv, false, false)),
                _ => Some("empty cells (gaps)"),
            };
            match (reason, xv, yv) {
                (None, Some(xv), Some(yv)) => {
                    drawn += 1;
                    points.push((xv, yv));
                }
                (w, xv, _) => {
                    *why.entry(w.unwrap_or("empty cells (gaps)")).or_default() += 1;
                    points.push((xv.unwrap_or(f64::NAN), f64::NAN));
                }
            }
        }
        let lost: usize = why.values().sum();
        if lost > 0 {
            let parts: Vec<String> = why.iter().map(|(w, n)| format!("{n} {w}")).collect();
            dropped.push(format!("column '{y}': {lost} of {rows} points not drawn: {}", parts.join(", ")));
        }
        series.push(Series { name: y.clone(), points, color: pal[k % pal.len()], markers: true });
    }
    if drawn == 0 {
        return Err(bad(format!("nothing to draw: {}", dropped.join("; "))));
    }
    let plot = LinePlot {
        title: name.into(),
        x_label: format!("{x}{}", if log_x { " (log scale)" } else { "" }),
        y_label: if ys.len() == 1 { ys[0].clone() } else { String::new() },
        log_x,
        log_y: false,
        series,
    };
    Ok(CsvPlot { plot, dropped })
}

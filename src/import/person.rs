//! The empty scene and the person's box, from the footage alone.
//!
//! - Background: the per-pixel, per-channel temporal median of frames spread
//!   over the clip ([`median`]); a person who keeps moving disappears from it.
//! - Boxes: on a copy reduced to at most [`DETECT_SIDE`] pixels a side, pixels
//!   whose largest channel difference to the background exceeds a threshold
//!   are foreground unless they look like a cast shadow ([`is_shadow`]:
//!   darker, same chromaticity); the largest 8-connected region is the person,
//!   its bounding box (scaled back, one reduced pixel of slack) the box.
//!   Frames where it covers less than [`MIN_AREA`] of the image have no box
//!   and take the nearest detected frame's ([`fill_gaps`]).

use crate::data::loader::Rgb;

/// Longest side of the reduced copy used for detection (pixels).
pub const DETECT_SIDE: usize = 320;
/// Smallest person region, as a fraction of the image.
pub const MIN_AREA: f64 = 0.002;

/// Per-pixel, per-channel median of same-sized frames.
pub fn median(frames: &[&Rgb]) -> Rgb {
    let (w, h) = (frames[0].width, frames[0].height);
    let mut out = vec![0u8; w * h * 3];
    let mut v = Vec::with_capacity(frames.len());
    for (i, o) in out.iter_mut().enumerate() {
        v.clear();
        v.extend(frames.iter().map(|f| f.data[i]));
        let m = v.len() / 2;
        *o = *v.select_nth_unstable(m).1;
    }
    Rgb { width: w, height: h, data: out }
}

/// The reduction factor for detection: the smallest integer making both sides
/// at most [`DETECT_SIDE`].
pub fn detect_factor(w: usize, h: usize) -> usize {
    w.max(h).div_ceil(DETECT_SIDE).max(1)
}

/// Box-filter reduction by an integer factor (partial blocks at the edges dropped).
pub fn reduce(im: &Rgb, f: usize) -> Rgb {
    let (w, h) = ((im.width / f).max(1), (im.height / f).max(1));
    let mut out = vec![0u8; w * h * 3];
    for y in 0..h {
        for x in 0..w {
            for c in 0..3 {
                let mut s = 0u32;
                let mut n = 0u32;
                for yy in y * f..((y + 1) * f).min(im.height) {
                    for xx in x * f..((x + 1) * f).min(im.width) {
                        s += im.data[(yy * im.width + xx) * 3 + c] as u32;
                        n += 1;
                    }
                }
                out[(y * w + x) * 3 + c] = (s / n.max(1)) as u8;
            }
        }
    }
    Rgb { width: w, height: h, data: out }
}

/// The person's box `[x0, y0, x1, y1]` in full-resolution pixels from a
/// reduced frame and the reduced background (factor `f`), or `None` when no
/// region of at least [`MIN_AREA`] differs by more than `threshold` (0..255).
pub fn detect(frame: &Rgb, background: &Rgb, f: usize, threshold: u8, full: (usize, usize)) -> Option<[f64; 4]> {
    let (w, h) = (frame.width, frame.height);
    let fg: Vec<bool> = (0..w * h)
        .map(|i| {
            let (p, b) = (&frame.data[3 * i..3 * i + 3], &background.data[3 * i..3 * i + 3]);
            (0..3).any(|c| p[c].abs_diff(b[c]) > threshold) && !is_shadow(p, b)
        })
        .collect();
    // Largest 8-connected region (iterative flood fill).
    let mut label = vec![0u32; w * h];
    let mut best: Option<(usize, [usize; 4])> = None;
    let mut stack = Vec::new();
    let mut next = 0u32;
    for start in 0..w * h {
        if !fg[start] || label[start] != 0 {
            continue;
        }
        next += 1;
        label[start] = next;
        stack.push(start);
        let (mut n, mut bb) = (0usize, [usize::MAX, usize::MAX, 0, 0]);
        while let Some(i) = stack.pop() {
            let (x, y) = (i % w, i / w);
            n += 1;
            bb = [bb[0].min(x), bb[1].min(y), bb[2].max(x), bb[3].max(y)];
            for dy in -1i64..=1 {
                for dx in -1i64..=1 {
                    let (xx, yy) = (x as i64 + dx, y as i64 + dy);
                    if xx < 0 || yy < 0 || xx >= w as i64 || yy >= h as i64 {
                        continue;
                    }
                    let j = yy as usize * w + xx as usize;
                    if fg[j] && label[j] == 0 {
                        label[j] = next;
                        stack.push(j);
                    }
                }
            }
        }
        if best.is_none_or(|(m, _)| n > m) {
            best = Some((n, bb));
        }
    }
    let (n, bb) = best?;
    if (n as f64) < MIN_AREA * (w * h) as f64 {
        return None;
    }
    let s = f as f64;
    let (fw, fh) = (full.0 as f64, full.1 as f64);
    Some([
        ((bb[0] as f64 - 1.0) * s).max(0.0),
        ((bb[1] as f64 - 1.0) * s).max(0.0),
        ((bb[2] as f64 + 2.0) * s).min(fw - 1.0),
        ((bb[3] as f64 + 2.0) * s).min(fh - 1.0),
    ])
}

/// A cast shadow: darker than the background in every channel (to 35 %
/// at most), with the background's chromaticity (normalised rgb within 0.03).
pub fn is_shadow(p: &[u8], b: &[u8]) -> bool {
    let (sp, sb) = (p.iter().map(|&v| v as f64).sum::<f64>(), b.iter().map(|&v| v as f64).sum::<f64>());
    if sb < 30.0 || sp > sb || sp < 0.35 * sb {
        return false;
    }
    (0..3).all(|c| p[c] <= b[c].saturating_add(4) && ((p[c] as f64 / sp.max(1.0)) - (b[c] as f64 / sb)).abs() < 0.03)
}

/// Gives each frame without a box the box of the nearest frame with one (the
/// earlier on ties); `None` when no frame has a box.
pub fn fill_gaps(boxes: &[Option<[f64; 4]>]) -> Option<Vec<[f64; 4]>> {
    let found: Vec<usize> = (0..boxes.len()).filter(|&i| boxes[i].is_some()).collect();
    if found.is_empty() {
        return None;
    }
    Some(
        (0..boxes.len())
            .map(|i| {
                boxes[i].unwrap_or_else(|| {
                    let k = found.partition_point(|&j| j < i);
                    let near = match (k.checked_sub(1).map(|a| found[a]), found.get(k)) {
                        (Some(a), Some(&b)) => {
                            if i - a <= b - i {
                                a
                            } else {
                                b
                            }
                        }
                        (Some(a), None) => a,
                        (None, Some(&b)) => b,
                        (None, None) => i,
                    };
                    boxes[near].unwrap_or_default()
                })
            })
            .collect(),
    )
}

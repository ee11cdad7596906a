//! `geoaware serve` against a server started on a free local port on a tiny
//! trained run (and a pose run): every endpoint, the same pixels as
//! `geoaware render`, bad inputs (unknown crops, angles out of range, broken
//! and oversized uploads, `../` paths, unknown fields and methods), several
//! clients at once, and a clean stop on Ctrl-C.

mod common;
#[path = "common/viewer.rs"]
mod viewer;
use viewer::*;

use std::io::{Read, Write};

use geoaware::serve::load::{load_test, view_mix, Client};

fn enc(s: &str) -> String {
    s.replace('/', "%2F")
}

fn error_of(r: &geoaware::serve::load::Reply) -> String {
    let v: serde_json::Value = serde_json::from_slice(&r.body).unwrap_or_else(|_| {
        panic!("status {} with a body that is not JSON: {}", r.status, String::from_utf8_lossy(&r.body))
    });
    v["error"].as_str().unwrap_or_default().to_string()
}

/// A raw request line, as a client that does not tidy `..` away sends it.
fn raw_get(url: &str, path: &str) -> String {
    let addr = url.trim_start_matches("http://");
    let mut s = std::net::TcpStream::connect(addr).unwrap();
    write!(s, "GET {path} HTTP/1.1\r\nHost: {addr}\r\nConnection: close\r\n\r\n").unwrap();
    let mut out = String::new();
    s.read_to_string(&mut out).unwrap();
    out
}

#[test]
fn every_endpoint_and_the_cli_pixels() {
    let Some((_, run, pose)) = runs() else { return };
    let srv = Server::start(run, Some(pose), &["--quiet"]);
    let c = Client::new();
    let get = |p: &str| c.get(&format!("{}{p}", srv.url)).unwrap();

    // The page and its parts.
    let page = get("/");
    assert_eq!(page.status, 200);
    assert!(page.content_type.starts_with("text/html"));
    assert!(String::from_utf8_lossy(&page.body).contains("/app.js"));
    assert_eq!(get("/app.js").status, 200);
    assert_eq!(get("/style.css").status, 200);

    // The run's info lists the crops.
    let info: serde_json::Value = serde_json::from_slice(&get("/api/info").body).unwrap();
    let size = info["size"].as_u64().unwrap() as u32;
    assert!(info["points"].as_u64().unwrap() > 0);
    let seqs = info["sequences"].as_array().unwrap();
    assert_eq!(seqs.len(), 3);
    assert!(seqs.iter().any(|s| s["subject"] == "S9" && s["split"] == "test" && s["cameras"][0] == "c0"));
    assert!(info["pose"]["dir"].as_str().is_some());

    // The crop as the network sees it.
    let crop = get(&format!("/api/crop.png?crop={}", enc(CROP)));
    assert_eq!((crop.status, crop.content_type.as_str()), (200, "image/png"));
    let img = image::load_from_memory(&crop.body).unwrap();
    assert_eq!((img.width(), img.height()), (size, size));

    // A view is the file `geoaware render` writes at that angle, byte for byte.
    let view = get(&format!("/api/view.png?crop={}&yaw=30", enc(CROP)));
    assert_eq!(view.status, 200);
    let cli = cli_view(run, CROP, 30.0, &run.parent().unwrap().join("render30"));
    assert!(view.body == cli, "the served view differs from geoaware render --yaw 30");
    // ... and another angle gives another picture.
    let other = get(&format!("/api/view.png?crop={}&yaw=-60&pitch=10&roll=5", enc(CROP)));
    assert_eq!(other.status, 200);
    assert_ne!(other.body, view.body);
    // As a download: the CLI's file name.
    let dl = get(&format!("/api/view.png?crop={}&yaw=30&download=1", enc(CROP)));
    assert_eq!(dl.body, cli);

    // Appearance of another crop, blended, and another camera's background.
    let swapped = get(&format!("/api/view.png?crop={}&yaw=30&appearance={}&blend=1", enc(CROP), enc("S1/walk/c1/3")));
    let half = get(&format!("/api/view.png?crop={}&yaw=30&appearance={}&blend=0.5", enc(CROP), enc("S1/walk/c1/3")));
    let bg = get(&format!("/api/view.png?crop={}&yaw=30&background=c2", enc(CROP)));
    let white = get(&format!("/api/view.png?crop={}&yaw=30&background=white", enc(CROP)));
    for (what, r) in [("swap", &swapped), ("blend", &half), ("camera background", &bg), ("white", &white)] {
        assert_eq!(r.status, 200, "{what}: {}", error_of(r));
        assert_ne!(r.body, view.body, "{what} changed nothing");
    }
    assert_ne!(swapped.body, half.body);

    // The turntable: 8 frames by default, N when asked.
    let gif = get(&format!("/api/turntable.gif?crop={}&frames=4", enc(CROP)));
    assert_eq!((gif.status, gif.content_type.as_str()), (200, "image/gif"));
    use image::AnimationDecoder;
    let frames = image::codecs::gif::GifDecoder::new(std::io::Cursor::new(&gif.body)).unwrap().into_frames();
    assert_eq!(frames.count(), 4);

    // The latent, the predicted pose, the ground truth and the frame's metrics.
    let lat: serde_json::Value =
        serde_json::from_slice(&get(&format!("/api/latent.json?crop={}&yaw=90", enc(CROP))).body).unwrap();
    let pts = lat["points"].as_array().unwrap();
    assert_eq!(pts.len() as u64, info["points"].as_u64().unwrap());
    assert_eq!(lat["pose"].as_array().unwrap().len(), 17);
    assert_eq!(lat["ground_truth"].as_array().unwrap().len(), 17);
    for k in ["mpjpe", "n_mpjpe", "p_mpjpe"] {
        let m = lat["metrics"][k].as_f64().unwrap();
        assert!(m.is_finite() && m > 0.0, "{k} = {m}");
    }
    // Turning the view turns the points about the vertical axis: their
    // distances from the origin stay.
    let lat0: serde_json::Value =
        serde_json::from_slice(&get(&format!("/api/latent.json?crop={}", enc(CROP))).body).unwrap();
    let norm = |p: &serde_json::Value| (0..3).map(|k| p[k].as_f64().unwrap().powi(2)).sum::<f64>().sqrt();
    for (a, b) in lat0["points"].as_array().unwrap().iter().zip(pts) {
        assert!((norm(a) - norm(b)).abs() < 1e-4 * (1.0 + norm(a)));
    }
    assert_ne!(lat0["points"], lat["points"]);

    // An upload is a crop; its views come back.
    let mut png = Vec::new();
    image::RgbImage::from_fn(80, 120, |x, y| image::Rgb([(x * 3) as u8, (y * 2) as u8, 90]))
        .write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png)
        .unwrap();
    let up = c.post(&format!("{}/api/upload", srv.url), &png).unwrap();
    assert_eq!(up.status, 200, "{}", error_of(&up));
    let id: serde_json::Value = serde_json::from_slice(&up.body).unwrap();
    let id = id["id"].as_str().unwrap().to_string();
    assert!(id.starts_with("upload:"));
    assert_eq!(get(&format!("/api/view.png?crop={id}&yaw=45")).status, 200);
    assert_eq!(get(&format!("/api/crop.png?crop={id}")).status, 200);
    let (status, rest) = srv.interrupt();
    assert!(status.success(), "serve exited with {status}");
    assert!(rest.contains("stopped after"), "{rest}");
}

#[test]
fn bad_requests_are_refused_and_the_server_goes_on() {
    let Some((_, run, _)) = runs() else { return };
    let srv = Server::start(run, None, &["--quiet"]);
    let c = Client::new();
    let get = |p: &str| c.get(&format!("{}{p}", srv.url)).unwrap();
    let cases: Vec<(String, u16, &str)> = vec![
        (format!("/api/view.png?crop={}", enc("S42/walk/c0/1")), 404, "no sequence S42/walk"),
        (format!("/api/view.png?crop={}", enc("S9/walk/c7/1")), 404, "no camera 'c7'"),
        (format!("/api/view.png?crop={}", enc("S9/walk/c0/999")), 404, "frame '999'"),
        (format!("/api/view.png?crop={}&yaw=400", enc(CROP)), 400, "yaw: 400 is not in [-360, 360]"),
        (format!("/api/view.png?crop={}&pitch=abc", enc(CROP)), 400, "pitch: 'abc' is not a number"),
        (format!("/api/view.png?crop={}&blend=1.5", enc(CROP)), 400, "blend"),
        (format!("/api/view.png?crop={}&yw=3", enc(CROP)), 400, "unknown field 'yw'"),
        (format!("/api/view.png?crop={}&background=c9", enc(CROP)), 400, "no camera 'c9'"),
        ("/api/view.png?yaw=3".into(), 400, "field 'crop' is missing"),
        (format!("/api/view.png?crop={}", enc("../../../etc/passwd")), 400, "is not a crop"),
        (format!("/api/view.png?crop={}", enc("/etc/passwd")), 400, "is not a crop"),
        ("/api/view.png?crop=upload:77".into(), 404, "no upload:77"),
        (format!("/api/turntable.gif?crop={}&frames=1000", enc(CROP)), 400, "frames"),
        (format!("/api/turntable.gif?crop={}&frames=2.5", enc(CROP)), 400, "whole number"),
        ("/api/nothing".into(), 404, "no such page"),
        ("/etc/passwd".into(), 404, "no such page"),
    ];
    for (path, status, says) in &cases {
        let r = get(path);
        assert_eq!(r.status, *status, "{path}: {}", String::from_utf8_lossy(&r.body));
        let e = error_of(&r);
        assert!(e.contains(says), "{path}: '{e}' does not say '{says}'");
    }
    // `..` sent as it is (a browser tidies it away; a script need not).
    for p in ["/../../../etc/passwd", "/api/../../etc/passwd", "/app.js/../../Cargo.toml"] {
        let r = raw_get(&srv.url, p);
        assert!(!r.contains("root:") && !r.contains("[package]"), "{p} answered a file: {r}");
        assert!(r.starts_with("HTTP/1.1 4"), "{p}: {}", r.lines().next().unwrap_or(""));
    }
    // Wrong method.
    let r = c.post(&format!("{}/api/view.png?crop={}", srv.url, enc(CROP)), b"x").unwrap();
    assert_eq!(r.status, 405);
    let r = get("/api/upload");
    assert_eq!(r.status, 405);
    // Broken, empty, foreign and oversized uploads.
    let url = format!("{}/api/upload", srv.url);
    let mut png = Vec::new();
    image::RgbImage::new(32, 32).write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png).unwrap();
    let truncated = &png[..png.len() / 2];
    let mut gif = Vec::new();
    image::RgbImage::new(8, 8).write_to(&mut std::io::Cursor::new(&mut gif), image::ImageFormat::Gif).unwrap();
    for (what, body, status, says) in [
        ("not an image", b"hello, world".to_vec(), 400, "not a PNG or JPEG"),
        ("empty", Vec::new(), 400, "empty"),
        ("truncated PNG", truncated.to_vec(), 400, "cannot be decoded"),
        ("GIF", gif, 400, "Gif"),
        ("over the limit", vec![0u8; geoaware::serve::MAX_UPLOAD_BYTES + 1], 413, "over"),
    ] {
        let r = c.post(&url, &body).unwrap();
        assert_eq!(r.status, status, "{what}: {}", String::from_utf8_lossy(&r.body));
        assert!(error_of(&r).contains(says), "{what}: {}", error_of(&r));
    }
    // A PNG whose header claims a huge size is refused before it is decoded.
    // (IHDR: bytes 8..33 = length, "IHDR", width, height, 5 bytes, CRC of type + data.)
    let mut huge = png.clone();
    huge[16..20].copy_from_slice(&100_000u32.to_be_bytes());
    huge[20..24].copy_from_slice(&100_000u32.to_be_bytes());
    let mut crc = flate2::Crc::new();
    crc.update(&huge[12..29]);
    huge[29..33].copy_from_slice(&crc.sum().to_be_bytes());
    let r = c.post(&url, &huge).unwrap();
    assert_eq!(r.status, 400, "{}", String::from_utf8_lossy(&r.body));
    assert!(error_of(&r).contains("limit"), "{}", error_of(&r));
    // Still serving.
    assert_eq!(get(&format!("/api/view.png?crop={}&yaw=10", enc(CROP))).status, 200);
    assert_eq!(get("/api/info").status, 200);
}

#[test]
fn concurrent_clients_get_every_answer() {
    let Some((_, run, _)) = runs() else { return };
    let srv = Server::start(run, None, &["--quiet"]);
    // 64 requests from 8 clients at once: views at 56 angles, latents, info.
    let r = load_test(&view_mix(&srv.url, CROP, 64), 8, 64);
    assert!(r.errors.is_empty(), "{:?}", r.errors);
    let all = r.latency.last().unwrap();
    assert_eq!((all.kind.as_str(), all.count), ("all", 64));
    eprintln!("{}", r.table());
    // The same view asked by two clients at once is the same picture.
    let url = format!("{}/api/view.png?crop={}&yaw=12.5", srv.url, enc(CROP));
    let got: Vec<Vec<u8>> = std::thread::scope(|s| {
        let hs: Vec<_> = (0..4).map(|_| s.spawn(|| Client::new().get(&url).unwrap().body)).collect();
        hs.into_iter().map(|h| h.join().unwrap()).collect()
    });
    assert!(got.windows(2).all(|w| w[0] == w[1]));
}

#[test]
fn serve_refuses_a_busy_port_and_a_bad_run() {
    let Some((_, run, _)) = runs() else { return };
    let srv = Server::start(run, None, &["--quiet"]);
    let port = srv.url.rsplit(':').next().unwrap().to_string();
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_geoaware"))
        .args(["serve", "--run"])
        .arg(run)
        .args(["--port", &port])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let e = String::from_utf8_lossy(&out.stderr);
    assert!(e.contains(&format!("cannot listen on 127.0.0.1:{port}")) && e.contains("--port 0"), "{e}");
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_geoaware"))
        .args(["serve", "--run", "/no/such/run", "--port", "0"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("/no/such/run"));
}

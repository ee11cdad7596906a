//! The viewer in a real browser: headless Chromium (Debian's `chromium`)
//! driven through WebDriver (`chromedriver`) loads the page of `geoaware
//! serve`, picks a crop, moves the yaw slider with the keyboard, waits for
//! the new view and checks that it is the file `geoaware render` writes at
//! that angle; then moves the slider step by step and records, for each
//! step, the time from the input event to the decoded image on screen (the
//! page's own measure, `window.viewerStats`); writes a screenshot and
//! `latency.json` under `target/serve_browser/`; then ticks the appearance
//! box and uploads a PNG through the file input, and waits for their views.
//!
//! With `REQUIRE_BROWSER=1` (set by `.ci/run`) a missing Chromium or
//! chromedriver fails; otherwise the test says so and returns. The run is
//! the tiny test run unless `GEOAWARE_VIEWER_RUN` (and optionally
//! `GEOAWARE_VIEWER_POSE`, `GEOAWARE_VIEWER_CROP`) name another, e.g. the
//! demo's, for the figures of docs/viewer.md.

mod common;
#[path = "common/viewer.rs"]
mod viewer;
use viewer::*;

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use base64::Engine as _;
use geoaware::serve::load::Client;
use serde_json::{json, Value};

const CHROMIUM: &str = "/usr/bin/chromium";
const CHROMEDRIVER: &str = "/usr/bin/chromedriver";
/// WebDriver's key code of the right arrow.
const ARROW_RIGHT: &str = "\u{E014}";
/// WebDriver's key of an element reference.
const ELEMENT: &str = "element-6066-11e4-a52e-4f735466cecf";

fn have_browser() -> bool {
    let ok = Path::new(CHROMIUM).exists() && Path::new(CHROMEDRIVER).exists();
    if !ok {
        if std::env::var("REQUIRE_BROWSER").as_deref() == Ok("1") {
            panic!("REQUIRE_BROWSER=1 but {CHROMIUM} or {CHROMEDRIVER} is missing (apt-get install chromium chromium-driver)");
        }
        eprintln!("SKIP: no {CHROMIUM} / {CHROMEDRIVER} (set REQUIRE_BROWSER=1 to make this a failure)");
    }
    ok
}

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port()
}

/// A chromedriver process and the browser it drives (`id`: WebDriver's handle on it).
struct Browser {
    driver: Child,
    base: String,
    id: String,
    client: Client,
}

impl Browser {
    fn start(profile: &Path) -> Browser {
        let port = free_port();
        let driver = Command::new(CHROMEDRIVER)
            .arg(format!("--port={port}"))
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .expect("start chromedriver");
        let base = format!("http://127.0.0.1:{port}");
        let client = Client::new();
        let t0 = Instant::now();
        while client.get(&format!("{base}/status")).map(|r| r.status != 200).unwrap_or(true) {
            assert!(t0.elapsed() < Duration::from_secs(30), "chromedriver did not answer on {base}");
            std::thread::sleep(Duration::from_millis(100));
        }
        let args = [
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--disable-quic",
            "--no-first-run",
            "--disable-background-networking",
            "--disable-component-update",
            "--disable-sync",
            "--window-size=1500,900",
        ];
        let mut args: Vec<String> = args.iter().map(|s| s.to_string()).collect();
        args.push(format!("--user-data-dir={}", profile.display()));
        let caps = json!({"capabilities": {"alwaysMatch": {
            "browserName": "chrome",
            "goog:chromeOptions": {"binary": CHROMIUM, "args": args}
        }}});
        let mut b = Browser { driver, base, id: String::new(), client };
        let r = b.call("POST", "/session", &caps);
        b.id = r["sessionId"].as_str().unwrap_or_else(|| panic!("no browser: {r}")).to_string();
        b
    }

    /// A WebDriver command; returns its `value`.
    fn call(&self, method: &str, path: &str, body: &Value) -> Value {
        let url = format!("{}{path}", self.base);
        let r = match method {
            "GET" => self.client.get(&url),
            _ => self.client.post(&url, body.to_string().as_bytes()),
        }
        .unwrap_or_else(|e| panic!("{method} {path}: {e}"));
        let v: Value = serde_json::from_slice(&r.body).unwrap();
        assert_eq!(r.status, 200, "{method} {path}: {v}");
        v["value"].clone()
    }

    fn cmd(&self, method: &str, what: &str, body: &Value) -> Value {
        self.call(method, &format!("/session/{}{what}", self.id), body)
    }

    fn js(&self, script: &str) -> Value {
        self.cmd("POST", "/execute/sync", &json!({"script": script, "args": []}))
    }

    /// Polls `script` until it returns true.
    fn wait_for(&self, what: &str, script: &str, timeout: Duration) {
        let t0 = Instant::now();
        while self.js(script) != json!(true) {
            let errors = self.js("return window.viewerStats ? window.viewerStats.errors : []");
            assert!(t0.elapsed() < timeout, "waited {timeout:?} for {what}; the page's errors: {errors}");
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    /// The element `css` selects (WebDriver's reference to it).
    fn element(&self, css: &str) -> String {
        let v = self.cmd("POST", "/element", &json!({"using": "css selector", "value": css}));
        v[ELEMENT].as_str().unwrap_or_else(|| panic!("no element {css}: {v}")).to_string()
    }

    /// Presses the right arrow in the focused element.
    fn press_right(&self) {
        let key = |t: &str| json!({"type": t, "value": ARROW_RIGHT});
        let actions =
            json!({"actions": [{"type": "key", "id": "keyboard", "actions": [key("keyDown"), key("keyUp")]}]});
        self.cmd("POST", "/actions", &actions);
    }
}

impl Drop for Browser {
    fn drop(&mut self) {
        if !self.id.is_empty() {
            let _ = self.client.delete(&format!("{}/session/{}", self.base, self.id));
        }
        let _ = self.driver.kill();
        let _ = self.driver.wait();
    }
}

/// The bytes of the image the page shows in `#view`.
const SHOWN_VIEW: &str = "const done = arguments[arguments.length - 1];
fetch(document.getElementById('view').src).then(r => r.arrayBuffer())
  .then(b => done(Array.from(new Uint8Array(b)))).catch(e => done(String(e)));";

#[test]
fn the_page_turns_the_person_with_the_slider() {
    if !have_browser() {
        return;
    }
    let given = std::env::var_os("GEOAWARE_VIEWER_RUN").map(PathBuf::from);
    let (run, pose, crop): (PathBuf, Option<PathBuf>, String) = match given {
        Some(r) => (
            r,
            std::env::var_os("GEOAWARE_VIEWER_POSE").map(PathBuf::from),
            std::env::var("GEOAWARE_VIEWER_CROP").unwrap_or_else(|_| "S9/walking/cam0/40".into()),
        ),
        None => {
            let Some((_, run, pose)) = runs() else { return };
            (run.clone(), Some(pose.clone()), CROP.to_string())
        }
    };
    let out = Path::new(env!("CARGO_MANIFEST_DIR")).join("target/serve_browser");
    let _ = std::fs::remove_dir_all(&out);
    std::fs::create_dir_all(&out).unwrap();
    let srv = Server::start(&run, pose.as_deref(), &["--quiet"]);
    let b = Browser::start(&out.join("profile"));
    b.cmd("POST", "/url", &json!({"url": format!("{}/?crop={crop}", srv.url)}));
    let long = Duration::from_secs(60);
    b.wait_for(
        "the first view",
        "const v = document.getElementById('view'); return !!v.dataset.url && v.complete;",
        long,
    );
    assert_eq!(b.js("return document.getElementById('crop-label').textContent"), json!(crop));

    // Yaw 29 set as a script would, then one real key press: 30.
    b.js("const e = document.getElementById('yaw'); e.value = 29; e.dispatchEvent(new Event('input')); e.focus(); return true;");
    b.press_right();
    b.wait_for(
        "the view at yaw 30",
        "return (document.getElementById('view').dataset.url || '').includes('yaw=30&pitch=0&roll=0');",
        long,
    );
    let shown = b.cmd("POST", "/execute/async", &json!({"script": SHOWN_VIEW, "args": []}));
    let shown: Vec<u8> = shown
        .as_array()
        .unwrap_or_else(|| panic!("reading the shown view: {shown}"))
        .iter()
        .map(|v| v.as_u64().unwrap() as u8)
        .collect();
    let cli = cli_view(&run, &crop, 30.0, &out.join("render30"));
    assert!(shown == cli, "the view the page shows at yaw 30 is not geoaware render's");
    if pose.is_some() {
        b.wait_for(
            "the frame's metrics",
            "return document.getElementById('metrics').textContent.includes('MPJPE');",
            long,
        );
    }

    // Twenty more key presses, each waited for: the slider-to-image latency.
    for k in 31..51 {
        b.press_right();
        let want = format!("yaw={k}&pitch=0&roll=0");
        b.wait_for(
            &want,
            &format!("return (document.getElementById('view').dataset.url || '').includes('{want}');"),
            long,
        );
    }
    let stats = b.js("return window.viewerStats");
    assert_eq!(stats["errors"], json!([]), "the page reported errors");
    let mut ms: Vec<f64> =
        stats["views"].as_array().unwrap().iter().rev().take(20).map(|v| v["ms"].as_f64().unwrap()).collect();
    let lat = geoaware::serve::load::Latency::of("slider to image", &mut ms);
    eprintln!(
        "slider to image over 20 key presses: p50 {:.1} ms, p90 {:.1} ms, max {:.1} ms",
        lat.p50_ms, lat.p90_ms, lat.max_ms
    );
    let report = json!({"run": run.display().to_string(), "crop": crop, "latency": lat, "views": stats["views"]});
    std::fs::write(out.join("latency.json"), serde_json::to_string_pretty(&report).unwrap()).unwrap();

    // A screenshot of the page as it stands.
    b.js("window.scrollTo(0, 0); return true;");
    let shot = b.cmd("GET", "/screenshot", &Value::Null);
    let png = base64::engine::general_purpose::STANDARD.decode(shot.as_str().unwrap()).unwrap();
    std::fs::write(out.join("screenshot.png"), &png).unwrap();
    let img = image::load_from_memory(&png).unwrap();
    assert!(img.width() >= 1000, "screenshot {} x {}", img.width(), img.height());
    eprintln!("screenshot: {}", out.join("screenshot.png").display());

    // Another crop's appearance: ticking the box asks for a swapped view.
    let tick = b.element("#use-appearance");
    b.cmd("POST", &format!("/element/{tick}/click"), &json!({}));
    b.wait_for(
        "the view with another appearance",
        "return (document.getElementById('view').dataset.url || '').includes('appearance=');",
        long,
    );
    // An upload through the file input: the page then shows its views.
    let file = b.element("#upload");
    let png = out.join("render30").join(geoaware::views::view_file_name(30.0, 0.0, 0.0));
    b.cmd("POST", &format!("/element/{file}/value"), &json!({"text": png.display().to_string()}));
    b.wait_for(
        "the uploaded crop's view",
        "return (document.getElementById('view').dataset.url || '').includes('crop=upload%3A');",
        long,
    );
    let label = b.js("return document.getElementById('crop-label').textContent");
    assert!(label.as_str().unwrap_or("").starts_with("upload:"), "{label}");
    assert_eq!(b.js("return window.viewerStats.errors"), json!([]), "the page reported errors");
}

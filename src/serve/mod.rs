//! `geoaware serve`: a local web page onto a trained run (docs/viewer.md).
//! The run is loaded once; a page (HTML, JS and CSS built into the binary)
//! and a small API answer on `http://HOST:PORT/`:
//!
//! | request | answer |
//! |---|---|
//! | `GET /` | the page |
//! | `GET /api/info` | the run, its crops (sequences, cameras, frames), the limits (JSON) |
//! | `GET /api/crop.png?crop=C` | the crop as the network sees it |
//! | `GET /api/view.png?crop=C&yaw=&pitch=&roll=&appearance=C2&blend=&background=` | one novel view (`&download=1`: as a file) |
//! | `GET /api/turntable.gif?...&frames=N` | N views round the vertical axis |
//! | `GET /api/latent.json?crop=C&yaw=&pitch=&roll=` | the latent points, the predicted pose, the ground truth and the frame's metrics |
//! | `POST /api/upload` | a PNG or JPEG as the body; answers `{"id": "upload:N"}` |
//!
//! A crop `C` is `SUBJECT/SEQUENCE/CAMERA/FRAME` of the run's dataset or an
//! upload's id: the API reads no file a client names. Errors are JSON
//! `{"error": ...}` with a 4xx status; the server keeps running.

pub mod load;
pub mod query;
pub mod viewer;

use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{mpsc, Arc};
use std::time::{Duration, Instant};

use axum::http::{header, StatusCode};
use axum::response::{IntoResponse, Response};

use crate::gpu::Gpu;
use crate::run::JobError;
use query::{fields, only, ViewQuery, MAX_FRAMES, VIEW_FIELDS};
pub use viewer::{ApiError, Viewer, MAX_UPLOAD_BYTES};

const PAGE: &str = include_str!("page/index.html");
const SCRIPT: &str = include_str!("page/app.js");
const STYLE: &str = include_str!("page/style.css");

/// What to serve, and where.
#[derive(Clone, Debug)]
pub struct ServeArgs {
    pub run: PathBuf,
    pub pose: Option<PathBuf>,
    pub data: Option<PathBuf>,
    pub host: String,
    /// 0: a free port, chosen by the system (printed on start).
    pub port: u16,
    /// Threads answering connections (the GPU work is done by one more
    /// thread, one request at a time, first come first served).
    pub workers: usize,
    /// No line per request on stderr.
    pub quiet: bool,
}

/// An answer: status, content type, body, and a file name to save it as.
pub struct Answer {
    pub status: u16,
    pub content_type: &'static str,
    pub body: Vec<u8>,
    pub file_name: Option<String>,
}

impl Answer {
    fn ok(content_type: &'static str, body: Vec<u8>) -> Self {
        Self { status: 200, content_type, body, file_name: None }
    }
    fn json(v: &serde_json::Value) -> Self {
        Self::ok("application/json", v.to_string().into_bytes())
    }
    fn error(e: &ApiError) -> Self {
        let body = serde_json::json!({ "error": e.message }).to_string().into_bytes();
        Self { status: e.status, content_type: "application/json", body, file_name: None }
    }
}

/// Counts of a server's life, printed when it stops.
#[derive(Debug, Default)]
pub struct Counts {
    pub requests: AtomicU64,
    /// Answers with a 4xx status.
    pub refused: AtomicU64,
    /// Answers with a 5xx status.
    pub failed: AtomicU64,
}

/// The paths the API knows (a known path with another method is a 405).
const PATHS: [&str; 10] = [
    "/",
    "/index.html",
    "/app.js",
    "/style.css",
    "/api/info",
    "/api/crop.png",
    "/api/view.png",
    "/api/turntable.gif",
    "/api/latent.json",
    "/api/upload",
];

/// The frames field of a turntable: a whole number in [2, MAX_FRAMES].
fn frames_field(f: &std::collections::HashMap<String, String>) -> Result<usize, ApiError> {
    let n = query::number(f, "frames", 8.0, 2.0, MAX_FRAMES as f64).map_err(ApiError::bad)?;
    if n.fract() != 0.0 {
        return Err(ApiError::bad(format!("frames: {n} is not a whole number")));
    }
    Ok(n as usize)
}

/// The answers that need no GPU: the page and the run's info (`None`: ask
/// the viewer).
fn static_answer(method: &str, path: &str, info: &[u8]) -> Option<Answer> {
    if method != "GET" {
        return None;
    }
    Some(match path {
        "/" | "/index.html" => Answer::ok("text/html; charset=utf-8", PAGE.into()),
        "/app.js" => Answer::ok("text/javascript; charset=utf-8", SCRIPT.into()),
        "/style.css" => Answer::ok("text/css; charset=utf-8", STYLE.into()),
        "/api/info" => Answer::ok("application/json", info.to_vec()),
        _ => return None,
    })
}

/// Answers one request (`method` as HTTP spells it; `body`: an upload's,
/// None when it was over [`MAX_UPLOAD_BYTES`]) from `viewer`, on `gpu`;
/// `info` is the answer of `/api/info` ([`Viewer::info`], made once).
pub fn route(gpu: &Gpu, viewer: &mut Viewer, info: &[u8], method: &str, url: &str, body: Option<&[u8]>) -> Answer {
    let (path, q) = url.split_once('?').unwrap_or((url, ""));
    let view_query = |extra: &[&str]| -> Result<(ViewQuery, std::collections::HashMap<String, String>), ApiError> {
        let f = fields(q).map_err(ApiError::bad)?;
        let known: Vec<&str> = VIEW_FIELDS.iter().chain(extra).copied().collect();
        only(&f, &known).map_err(ApiError::bad)?;
        Ok((query::view(&f).map_err(ApiError::bad)?, f))
    };
    if let Some(a) = static_answer(method, path, info) {
        return a;
    }
    let answer = match (method, path) {
        ("GET", "/api/crop.png") => (|| {
            let f = fields(q).map_err(ApiError::bad)?;
            only(&f, &["crop"]).map_err(ApiError::bad)?;
            let c = query::crop(&f).map_err(ApiError::bad)?;
            Ok(Answer::ok("image/png", viewer.crop_png(&c)?))
        })(),
        ("GET", "/api/view.png") => (|| {
            let (v, f) = view_query(&["download"])?;
            let mut a = Answer::ok("image/png", viewer.view_png(gpu, &v)?);
            if f.get("download").is_some_and(|d| d == "1") {
                a.file_name = Some(crate::views::view_file_name(v.yaw, v.pitch, v.roll));
            }
            Ok(a)
        })(),
        ("GET", "/api/turntable.gif") => (|| {
            let (v, f) = view_query(&["frames"])?;
            let n = frames_field(&f)?;
            let mut a = Answer::ok("image/gif", viewer.turntable(gpu, &v, n)?);
            a.file_name = Some("turntable.gif".into());
            Ok(a)
        })(),
        ("GET", "/api/latent.json") => (|| {
            let (v, _) = view_query(&[])?;
            Ok(Answer::json(&viewer.latent(gpu, &v)?))
        })(),
        ("POST", "/api/upload") => match body {
            Some(b) => viewer.upload(b).map(|v| Answer::json(&v)),
            None => Err(ApiError { status: 413, message: format!("the upload is over {MAX_UPLOAD_BYTES} bytes") }),
        },
        (m, p) if PATHS.contains(&p) => Err(ApiError { status: 405, message: format!("{p} does not answer {m}") }),
        (_, p) => Err(ApiError::not_found(format!("no such page or API: {p} (the API: GET /api/info)"))),
    };
    answer.unwrap_or_else(|e| Answer::error(&e))
}

/// A request for the GPU thread, and where its answer goes.
struct Job {
    method: String,
    url: String,
    body: Option<Vec<u8>>,
    reply: tokio::sync::oneshot::Sender<Answer>,
}

/// What every connection's handler shares.
struct Shared {
    jobs: mpsc::Sender<Job>,
    info: Vec<u8>,
    counts: Counts,
    quiet: bool,
}

fn respond(a: Answer) -> Response {
    let status = StatusCode::from_u16(a.status).unwrap_or(StatusCode::INTERNAL_SERVER_ERROR);
    let mut r = (status, [(header::CONTENT_TYPE, a.content_type)], a.body).into_response();
    if let Some(v) = a.file_name.and_then(|n| format!("attachment; filename=\"{n}\"").parse().ok()) {
        r.headers_mut().insert(header::CONTENT_DISPOSITION, v);
    }
    r
}

/// Every request: the page and the info answered here, the rest by the GPU thread.
async fn handle(
    axum::extract::State(sh): axum::extract::State<Arc<Shared>>,
    method: axum::http::Method,
    uri: axum::http::Uri,
    body: axum::body::Body,
) -> Response {
    let t0 = Instant::now();
    let url = uri.path_and_query().map(|p| p.as_str().to_string()).unwrap_or_else(|| uri.path().to_string());
    let method = method.as_str().to_string();
    let answer = match static_answer(&method, uri.path(), &sh.info) {
        Some(a) => a,
        None => {
            let body = if method == "POST" {
                axum::body::to_bytes(body, MAX_UPLOAD_BYTES).await.ok().map(|b| b.to_vec())
            } else {
                Some(Vec::new())
            };
            let (reply, answer) = tokio::sync::oneshot::channel();
            let gone = || Answer::error(&ApiError { status: 503, message: "the server is stopping".into() });
            if sh.jobs.send(Job { method: method.clone(), url: url.clone(), body, reply }).is_err() {
                gone()
            } else {
                answer.await.unwrap_or_else(|_| gone())
            }
        }
    };
    sh.counts.requests.fetch_add(1, Ordering::Relaxed);
    match answer.status {
        400..=499 => sh.counts.refused.fetch_add(1, Ordering::Relaxed),
        500.. => sh.counts.failed.fetch_add(1, Ordering::Relaxed),
        _ => 0,
    };
    if !sh.quiet {
        eprintln!("{method} {} {} {:.1} ms", uri.path(), answer.status, t0.elapsed().as_secs_f64() * 1e3);
    }
    respond(answer)
}

/// `geoaware serve`: loads the run, listens on `host:port`, calls `ready`
/// with the address, and answers until `stop` is set (Ctrl-C); requests
/// under way are answered before it returns.
pub fn serve(gpu: &Gpu, a: &ServeArgs, stop: &AtomicBool, ready: impl FnOnce(SocketAddr)) -> Result<Counts, JobError> {
    let mut viewer = Viewer::open(gpu, &a.run, a.pose.as_deref(), a.data.as_deref())?;
    let info = viewer.info().map_err(|e| JobError::Usage(e.message))?.to_string().into_bytes();
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(a.workers.max(1))
        .enable_io()
        .enable_time()
        .build()
        .map_err(|e| JobError::Usage(format!("cannot start the server's threads: {e}")))?;
    let listener = rt.block_on(tokio::net::TcpListener::bind((a.host.as_str(), a.port))).map_err(|e| {
        JobError::Usage(format!(
            "cannot listen on {}:{}: {e} (another --port, or --port 0 for a free one)",
            a.host, a.port
        ))
    })?;
    let addr = listener.local_addr().map_err(|e| JobError::Usage(format!("the listening address: {e}")))?;
    let (jobs, queue) = mpsc::channel::<Job>();
    let shared = Arc::new(Shared { jobs, info: info.clone(), counts: Counts::default(), quiet: a.quiet });
    ready(addr);
    let done = AtomicBool::new(false);
    std::thread::scope(|s| {
        // The GPU thread: one request at a time, in the order they came;
        // ends when the last handler (and its sender) is gone.
        s.spawn(move || {
            for job in queue {
                let answer = route(gpu, &mut viewer, &info, &job.method, &job.url, job.body.as_deref());
                let _ = job.reply.send(answer);
            }
        });
        // Watches `stop` and tells the server (whose shutdown signal must own its data).
        let (tell, told) = tokio::sync::oneshot::channel::<()>();
        let done = &done;
        s.spawn(move || {
            while !stop.load(Ordering::Relaxed) && !done.load(Ordering::Relaxed) {
                std::thread::sleep(Duration::from_millis(100));
            }
            let _ = tell.send(());
        });
        let app = axum::Router::new().fallback(handle).with_state(shared.clone());
        let served = rt.block_on(async {
            use axum::serve::ListenerExt;
            // Small answers go out at once (no Nagle delay).
            let listener = listener.tap_io(|tcp| {
                let _ = tcp.set_nodelay(true);
            });
            let stopped = async {
                let _ = told.await;
            };
            axum::serve(listener, app).with_graceful_shutdown(stopped).await
        });
        done.store(true, Ordering::Relaxed);
        drop(rt);
        let counts = Arc::try_unwrap(shared).map(|sh| sh.counts).unwrap_or_default();
        served.map_err(|e| JobError::Usage(format!("serving: {e}")))?;
        Ok(counts)
    })
}

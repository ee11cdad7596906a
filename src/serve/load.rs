//! A bounded local load test of a viewer (`geoaware bench serve`): a fixed
//! number of requests from a few concurrent clients, each timed; it stops
//! by itself and reports every error and the latency percentiles per kind
//! of request.

use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;
use std::time::{Duration, Instant};

/// A plain HTTP client (no redirects followed; 4xx / 5xx are answers, not errors).
pub struct Client {
    agent: ureq::Agent,
}

/// An answer: status, content type and body.
pub struct Reply {
    pub status: u16,
    pub content_type: String,
    pub body: Vec<u8>,
}

impl Default for Client {
    fn default() -> Self {
        Self::new()
    }
}

impl Client {
    pub fn new() -> Self {
        let cfg = ureq::Agent::config_builder()
            .http_status_as_error(false)
            .max_redirects(0)
            .timeout_global(Some(Duration::from_secs(120)))
            .build();
        Self { agent: ureq::Agent::new_with_config(cfg) }
    }

    fn reply(r: Result<ureq::http::Response<ureq::Body>, ureq::Error>) -> Result<Reply, String> {
        let mut r = r.map_err(|e| e.to_string())?;
        let status = r.status().as_u16();
        let content_type =
            r.headers().get("content-type").and_then(|v| v.to_str().ok()).unwrap_or_default().to_string();
        let body = r.body_mut().with_config().limit(64 << 20).read_to_vec().map_err(|e| e.to_string())?;
        Ok(Reply { status, content_type, body })
    }

    /// GET `url`.
    pub fn get(&self, url: &str) -> Result<Reply, String> {
        Self::reply(self.agent.get(url).call())
    }

    /// DELETE `url`.
    pub fn delete(&self, url: &str) -> Result<Reply, String> {
        Self::reply(self.agent.delete(url).call())
    }

    /// POST `body` to `url`.
    pub fn post(&self, url: &str, body: &[u8]) -> Result<Reply, String> {
        Self::reply(self.agent.post(url).send(body))
    }
}

/// Latency percentiles of one kind of request (milliseconds).
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct Latency {
    pub kind: String,
    pub count: usize,
    pub p50_ms: f64,
    pub p90_ms: f64,
    pub p99_ms: f64,
    pub max_ms: f64,
}

impl Latency {
    /// The percentiles of `ms` (nearest rank).
    pub fn of(kind: &str, ms: &mut [f64]) -> Self {
        ms.sort_by(f64::total_cmp);
        let at = |q: f64| {
            if ms.is_empty() {
                return 0.0;
            }
            let rank = ((q * ms.len() as f64).ceil() as usize).clamp(1, ms.len());
            ms[rank - 1]
        };
        Self { kind: kind.into(), count: ms.len(), p50_ms: at(0.5), p90_ms: at(0.9), p99_ms: at(0.99), max_ms: at(1.0) }
    }
}

/// What a load test measured.
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct LoadReport {
    pub requests: usize,
    pub clients: usize,
    pub wall_s: f64,
    /// Requests that failed or were not answered 200, with why.
    pub errors: Vec<String>,
    /// Per kind of request, then `all`.
    pub latency: Vec<Latency>,
}

impl LoadReport {
    /// A table of the percentiles.
    pub fn table(&self) -> String {
        let mut t = format!(
            "{} requests from {} clients in {:.2} s ({:.1} requests/s), {} errors\n\n\
             | request | count | p50 ms | p90 ms | p99 ms | max ms |\n|---|---:|---:|---:|---:|---:|\n",
            self.requests,
            self.clients,
            self.wall_s,
            self.requests as f64 / self.wall_s.max(1e-9),
            self.errors.len()
        );
        for l in &self.latency {
            t.push_str(&format!(
                "| {} | {} | {:.1} | {:.1} | {:.1} | {:.1} |\n",
                l.kind, l.count, l.p50_ms, l.p90_ms, l.p99_ms, l.max_ms
            ));
        }
        t
    }
}

/// Sends `requests` GETs from `clients` threads, the i-th request to
/// `urls[i % urls.len()]` (each a `(kind, url)`), and times each.
pub fn load_test(urls: &[(String, String)], clients: usize, requests: usize) -> LoadReport {
    let next = AtomicUsize::new(0);
    let times: Mutex<Vec<(usize, f64)>> = Mutex::new(Vec::new());
    let errors: Mutex<Vec<String>> = Mutex::new(Vec::new());
    let t0 = Instant::now();
    std::thread::scope(|s| {
        for _ in 0..clients.max(1) {
            s.spawn(|| {
                let client = Client::new();
                loop {
                    let i = next.fetch_add(1, Ordering::Relaxed);
                    if i >= requests || urls.is_empty() {
                        break;
                    }
                    let k = i % urls.len();
                    let t = Instant::now();
                    let r = client.get(&urls[k].1);
                    let ms = t.elapsed().as_secs_f64() * 1e3;
                    match r {
                        Ok(r) if r.status == 200 => times.lock().expect("lock").push((k, ms)),
                        Ok(r) => errors.lock().expect("lock").push(format!(
                            "{}: status {} ({})",
                            urls[k].1,
                            r.status,
                            String::from_utf8_lossy(&r.body)
                        )),
                        Err(e) => errors.lock().expect("lock").push(format!("{}: {e}", urls[k].1)),
                    }
                }
            });
        }
    });
    let wall_s = t0.elapsed().as_secs_f64();
    let times = times.into_inner().expect("lock");
    let mut kinds: Vec<&str> = Vec::new();
    for u in urls {
        if !kinds.contains(&u.0.as_str()) {
            kinds.push(&u.0);
        }
    }
    let mut latency: Vec<Latency> = kinds
        .iter()
        .map(|kind| {
            let mut ms: Vec<f64> = times.iter().filter(|(k, _)| urls[*k].0 == *kind).map(|t| t.1).collect();
            Latency::of(kind, &mut ms)
        })
        .collect();
    latency.push(Latency::of("all", &mut times.iter().map(|t| t.1).collect::<Vec<_>>()));
    LoadReport { requests, clients, wall_s, errors: errors.into_inner().expect("lock"), latency }
}

/// The request mix of `geoaware bench serve` on `crop`: views at `requests`
/// different angles (none answered from the cache), with every eighth
/// request a latent and every sixteenth the run's info.
pub fn view_mix(base: &str, crop: &str, requests: usize) -> Vec<(String, String)> {
    let enc: String = form_urlencoded::byte_serialize(crop.as_bytes()).collect();
    (0..requests)
        .map(|i| {
            let yaw = -180.0 + (i as f64 * 360.0 / requests.max(1) as f64);
            if i % 16 == 15 {
                ("info".into(), format!("{base}/api/info"))
            } else if i % 8 == 7 {
                ("latent".into(), format!("{base}/api/latent.json?crop={enc}&yaw={yaw:.2}"))
            } else {
                ("view".into(), format!("{base}/api/view.png?crop={enc}&yaw={yaw:.2}"))
            }
        })
        .collect()
}

/// `geoaware bench serve`: serves `a` on a free local port in this process
/// sends it [`view_mix`] on `crop` (`requests` requests from `clients`
/// clients; the first view of the crop is asked once before, so loading the
/// crop is not timed) and stops it.
pub fn bench_serve(
    gpu: &crate::gpu::Gpu,
    a: &super::ServeArgs,
    crop: &str,
    requests: usize,
    clients: usize,
) -> Result<LoadReport, crate::run::JobError> {
    let stop = std::sync::atomic::AtomicBool::new(false);
    let (tx, rx) = std::sync::mpsc::channel();
    let a = super::ServeArgs { host: "127.0.0.1".into(), port: 0, quiet: true, ..a.clone() };
    std::thread::scope(|s| {
        let server = s.spawn(|| {
            super::serve(gpu, &a, &stop, move |addr| {
                let _ = tx.send(addr);
            })
        });
        let report = rx.recv().ok().map(|addr| {
            let base = format!("http://{addr}");
            let enc: String = form_urlencoded::byte_serialize(crop.as_bytes()).collect();
            let warm = Client::new().get(&format!("{base}/api/view.png?crop={enc}&yaw=0.5"));
            let mut r = load_test(&view_mix(&base, crop, requests), clients, requests);
            match warm {
                Ok(w) if w.status == 200 => {}
                Ok(w) => {
                    r.errors.insert(0, format!("first view: status {}: {}", w.status, String::from_utf8_lossy(&w.body)))
                }
                Err(e) => r.errors.insert(0, format!("first view: {e}")),
            }
            r
        });
        stop.store(true, std::sync::atomic::Ordering::Relaxed);
        let served = server.join().map_err(|_| crate::run::JobError::Usage("the server thread panicked".into()))?;
        served?;
        report.ok_or_else(|| crate::run::JobError::Usage("the server stopped before it listened".into()))
    })
}

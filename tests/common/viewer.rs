#![allow(dead_code)]
//! A tiny trained run, a pose run on it, and `geoaware serve` started on a
//! free local port: what the viewer's tests share.

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::OnceLock;

use geoaware::data::fixture::{self, FixtureSpec};
use geoaware::pose::train::{self as pose, PoseOptions};
use geoaware::train::{self, TrainOptions};

/// The crop the tests look at (a held-out subject's).
pub const CROP: &str = "S9/walk/c0/6";

/// (dataset, stage-one run, pose run), made once per test process.
pub fn runs() -> Option<&'static (PathBuf, PathBuf, PathBuf)> {
    static RUNS: OnceLock<Option<(PathBuf, PathBuf, PathBuf)>> = OnceLock::new();
    RUNS.get_or_init(|| {
        let gpu = crate::common::gpu()?;
        let dir = std::env::temp_dir().join(format!("geoaware-serve-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let spec = FixtureSpec {
            subjects: vec![("S1".into(), "train".into()), ("S5".into(), "train".into()), ("S9".into(), "test".into())],
            frames: 10,
            width: 96,
            height: 96,
            ..FixtureSpec::default()
        };
        let data = dir.join("data");
        fixture::write(&data, &spec).unwrap();
        let nvs = dir.join("nvs");
        let o = TrainOptions {
            config: Some(Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/tiny.toml")),
            overrides: vec![
                format!("data.root={}", data.display()),
                "train.steps=40".into(),
                "train.preview_every=0".into(),
            ],
            out: nvs.clone(),
            resume: false,
            quiet: true,
        };
        train::train(gpu, &o).unwrap();
        let pose_dir = dir.join("pose");
        let overrides = vec![
            format!("nvs_run=\"{}\"", nvs.display()),
            "labels=\"S1\"".into(),
            "fps=50".into(),
            "mlp.hidden=64".into(),
            "train.steps=30".into(),
            "train.batch=16".into(),
        ];
        pose::train_pose(gpu, &PoseOptions { config: None, overrides, out: pose_dir.clone(), quiet: true }).unwrap();
        Some((data, nvs, pose_dir))
    })
    .as_ref()
}

/// A `geoaware serve` process; killed when dropped.
pub struct Server {
    pub child: Child,
    /// `http://127.0.0.1:PORT`
    pub url: String,
    pub stderr: PathBuf,
}

impl Server {
    /// Starts `geoaware serve --run RUN [--pose POSE] --port 0` and waits for
    /// the line that gives its address.
    pub fn start(run: &Path, pose: Option<&Path>, extra: &[&str]) -> Server {
        let stderr = std::env::temp_dir().join(format!(
            "geoaware-serve-{}-{}.err",
            std::process::id(),
            std::time::UNIX_EPOCH.elapsed().unwrap().as_nanos()
        ));
        let mut cmd = Command::new(env!("CARGO_BIN_EXE_geoaware"));
        cmd.args(["serve", "--run"]).arg(run).args(["--port", "0"]).args(extra);
        if let Some(p) = pose {
            cmd.arg("--pose").arg(p);
        }
        let mut child = cmd
            .stdout(Stdio::piped())
            .stderr(std::fs::File::create(&stderr).unwrap())
            .spawn()
            .expect("start geoaware serve");
        let mut line = String::new();
        BufReader::new(child.stdout.as_mut().unwrap()).read_line(&mut line).unwrap();
        let url = line
            .split_whitespace()
            .find(|w| w.starts_with("http://"))
            .map(|u| u.trim_end_matches('/').to_string())
            .unwrap_or_else(|| {
                panic!("no address in '{line}'; stderr: {}", std::fs::read_to_string(&stderr).unwrap_or_default())
            });
        Server { child, url, stderr }
    }

    /// Sends SIGINT (what Ctrl-C sends) and waits; returns the exit status
    /// and what the server printed on stdout after its first line.
    pub fn interrupt(mut self) -> (std::process::ExitStatus, String) {
        let pid = self.child.id().to_string();
        assert!(Command::new("kill").args(["-INT", &pid]).status().unwrap().success());
        let mut rest = String::new();
        use std::io::Read;
        if let Some(mut out) = self.child.stdout.take() {
            out.read_to_string(&mut rest).unwrap();
        }
        let status = self.child.wait().unwrap();
        if !status.success() {
            eprintln!("serve's stderr: {}", std::fs::read_to_string(&self.stderr).unwrap_or_default());
        }
        (status, rest)
    }
}

impl Drop for Server {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// `geoaware render` of `crop` at one yaw into `out`: the view file's bytes.
pub fn cli_view(run: &Path, crop: &str, yaw: f64, out: &Path) -> Vec<u8> {
    let st = Command::new(env!("CARGO_BIN_EXE_geoaware"))
        .args(["render", "--run"])
        .arg(run)
        .args(["--image", crop, "--yaw", &yaw.to_string(), "--out"])
        .arg(out)
        .output()
        .unwrap();
    assert!(st.status.success(), "render failed: {}", String::from_utf8_lossy(&st.stderr));
    std::fs::read(out.join(geoaware::views::view_file_name(yaw, 0.0, 0.0))).unwrap()
}

//! The sweep on a real Slurm: a one-node cluster on this machine
//! (`munged`, `slurmctld`, `slurmd` from Debian's `slurm-wlm` and `munge`,
//! with a `slurm.conf` written here), the scripts of `geoaware sweep --plan
//! --slurm` submitted with `submit.sh` (stage one, then the array of cells,
//! then the collect, each waiting on the one before), and the collected
//! tables compared with the in-process sweep's, byte for byte. The daemons
//! are stopped at the end.
//!
//! With `REQUIRE_SLURM=1` (set by `.ci/run`) missing programs fail; a
//! cluster that does not start fails with the daemons' logs.

mod common;
#[path = "common/sweep.rs"]
mod sweep_fixture;
use common::*;
use sweep_fixture::*;

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use geoaware::sweep::{run_sweep, SweepOptions};

const PROGRAMS: [&str; 7] = ["munged", "munge", "slurmctld", "slurmd", "sbatch", "squeue", "sinfo"];

fn which(p: &str) -> bool {
    Command::new("sh")
        .arg("-c")
        .arg(format!("command -v {p}"))
        .stdout(Stdio::null())
        .status()
        .is_ok_and(|s| s.success())
}

fn have_slurm() -> bool {
    let missing: Vec<&str> = PROGRAMS.iter().copied().filter(|p| !which(p)).collect();
    let root = Command::new("id").arg("-u").output().is_ok_and(|o| String::from_utf8_lossy(&o.stdout).trim() == "0");
    if missing.is_empty() && root {
        return true;
    }
    let why = if !missing.is_empty() {
        format!("{} missing (apt-get install slurm-wlm munge)", missing.join(", "))
    } else {
        "not root (slurmd runs jobs as their users)".into()
    };
    if std::env::var("REQUIRE_SLURM").as_deref() == Ok("1") {
        panic!("REQUIRE_SLURM=1 but {why}");
    }
    eprintln!("SKIP: {why} (set REQUIRE_SLURM=1 to make this a failure)");
    false
}

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port()
}

/// A one-node cluster: its config, its daemons, and munged when it started it.
struct Cluster {
    dir: PathBuf,
    conf: PathBuf,
    daemons: Vec<Child>,
    started_munged: bool,
}

impl Cluster {
    fn logs(&self) -> String {
        let mut t = String::new();
        for f in ["slurmctld.log", "slurmd.log", "/var/log/munge/munged.log"] {
            let text = std::fs::read_to_string(self.dir.join(f)).unwrap_or_default();
            let tail: Vec<&str> = text.lines().rev().take(30).collect();
            t += &format!("--- {f} (last lines)\n{}\n", tail.into_iter().rev().collect::<Vec<_>>().join("\n"));
        }
        t
    }

    fn cmd(&self, program: &str) -> Command {
        let mut c = Command::new(program);
        c.env("SLURM_CONF", &self.conf);
        c
    }

    fn start(dir: &Path) -> Cluster {
        let _ = std::fs::remove_dir_all(dir);
        for d in ["state", "spool"] {
            std::fs::create_dir_all(dir.join(d)).unwrap();
        }
        let host =
            String::from_utf8(Command::new("hostname").arg("-s").output().unwrap().stdout).unwrap().trim().to_string();
        let mem_mb = std::fs::read_to_string("/proc/meminfo")
            .ok()
            .and_then(|m| {
                m.lines()
                    .find(|l| l.starts_with("MemTotal:"))
                    .and_then(|l| l.split_whitespace().nth(1)?.parse::<u64>().ok())
            })
            .map(|kb| kb / 1024 * 3 / 4)
            .unwrap_or(2048);
        let cpus = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(2);
        let d = dir.display();
        let conf = dir.join("slurm.conf");
        std::fs::write(
            &conf,
            format!(
                "ClusterName=geoaware\nSlurmctldHost={host}\nSlurmUser=root\nSlurmdUser=root\nAuthType=auth/munge\n\
                 SlurmctldPort={}\nSlurmdPort={}\nStateSaveLocation={d}/state\nSlurmdSpoolDir={d}/spool\n\
                 SlurmctldPidFile={d}/slurmctld.pid\nSlurmdPidFile={d}/slurmd.pid\n\
                 SlurmctldLogFile={d}/slurmctld.log\nSlurmdLogFile={d}/slurmd.log\n\
                 ProctrackType=proctrack/linuxproc\nTaskPlugin=task/none\nJobAcctGatherType=jobacct_gather/none\n\
                 SelectType=select/cons_tres\nSelectTypeParameters=CR_CPU\nSchedulerType=sched/builtin\n\
                 SchedulerParameters=sched_interval=2\nReturnToService=2\nMpiDefault=none\n\
                 NodeName={host} CPUs={cpus} RealMemory={mem_mb} State=UNKNOWN\n\
                 PartitionName=debug Nodes=ALL Default=YES MaxTime=INFINITE State=UP\n",
                free_port(),
                free_port()
            ),
        )
        .unwrap();
        let mut c = Cluster { dir: dir.into(), conf, daemons: Vec::new(), started_munged: false };
        // munged: reuse a running one, else start it as the munge user.
        let munge_ok = || {
            Command::new("sh")
                .arg("-c")
                .arg("munge -n | unmunge")
                .stdout(Stdio::null())
                .stderr(Stdio::null())
                .status()
                .is_ok_and(|s| s.success())
        };
        if !munge_ok() {
            let setup = "set -e; mkdir -p /run/munge /var/log/munge /var/lib/munge /etc/munge; \
                [ -s /etc/munge/munge.key ] || dd if=/dev/urandom of=/etc/munge/munge.key bs=128 count=1 2>/dev/null; \
                chown -R munge:munge /run/munge /var/log/munge /var/lib/munge /etc/munge; chmod 400 /etc/munge/munge.key";
            assert!(Command::new("sh").arg("-c").arg(setup).status().unwrap().success(), "setting up munge");
            let st = Command::new("runuser").args(["-u", "munge", "--", "munged"]).output().unwrap();
            assert!(st.status.success(), "munged did not start: {}\n{}", String::from_utf8_lossy(&st.stderr), c.logs());
            c.started_munged = true;
            let t0 = Instant::now();
            while !munge_ok() {
                assert!(t0.elapsed() < Duration::from_secs(20), "munged does not answer:\n{}", c.logs());
                std::thread::sleep(Duration::from_millis(100));
            }
        }
        for daemon in ["slurmctld", "slurmd"] {
            let child = c.cmd(daemon).arg("-D").stdout(Stdio::null()).stderr(Stdio::null()).spawn().unwrap();
            c.daemons.push(child);
        }
        let t0 = Instant::now();
        loop {
            let o = c.cmd("sinfo").args(["-h", "-o", "%t"]).output().unwrap();
            let state = String::from_utf8_lossy(&o.stdout).trim().to_string();
            if state == "idle" {
                break;
            }
            assert!(t0.elapsed() < Duration::from_secs(60), "the node is '{state}' after 60 s:\n{}", c.logs());
            std::thread::sleep(Duration::from_millis(250));
        }
        eprintln!("slurm: one node up in {:.1} s", t0.elapsed().as_secs_f64());
        c
    }

    /// The jobs still queued or running.
    fn queued(&self) -> String {
        String::from_utf8_lossy(&self.cmd("squeue").args(["-h", "-o", "%i %j %T %r"]).output().unwrap().stdout)
            .trim()
            .to_string()
    }
}

impl Drop for Cluster {
    fn drop(&mut self) {
        for d in &mut self.daemons {
            let _ = d.kill();
            let _ = d.wait();
        }
        if self.started_munged {
            if let Ok(pid) = std::fs::read_to_string("/run/munge/munged.pid") {
                let _ = Command::new("kill").arg(pid.trim()).status();
            }
        }
    }
}

#[test]
fn slurm_runs_the_planned_cells_and_collects_the_same_tables() {
    if !have_slurm() {
        return;
    }
    let Some(gpu) = gpu() else { return };
    let (dir, cfg) = tiny_sweep();
    let reference = dir.join("in_process_ref");
    let opts = SweepOptions {
        config: Some(cfg.clone()),
        overrides: vec![],
        out: reference.clone(),
        ablations: false,
        quiet: true,
        binary: None,
    };
    run_sweep(gpu, &opts).unwrap();
    let want = tables(&reference);

    let t_all = Instant::now();
    let cluster = Cluster::start(&dir.join("slurm_cluster"));
    let out = dir.join("slurm_sweep");
    let s = |p: &Path| p.display().to_string();
    let o = geoaware(&["sweep", "--config", &s(cfg), "--out", &s(&out), "--plan", "--slurm"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let sbatch = std::fs::read_to_string(out.join("sweep.sbatch")).unwrap();
    assert!(sbatch.contains("#SBATCH --array=0-2\n") && !sbatch.contains("--gres"), "{sbatch}");
    assert!(std::fs::read_to_string(out.join("submit.sh")).unwrap().contains("--dependency=afterok:"));
    // The jobs inherit the fixed routes of the in-process reference (see `command`).
    let sub = cluster.cmd("bash").env("GEOAWARE_AUTOTUNE", "off").arg(out.join("submit.sh")).output().unwrap();
    assert!(sub.status.success(), "submit.sh: {}\n{}", String::from_utf8_lossy(&sub.stderr), cluster.logs());
    eprintln!("{}", String::from_utf8_lossy(&sub.stdout).trim());
    let t0 = Instant::now();
    loop {
        let q = cluster.queued();
        if q.is_empty() {
            break;
        }
        assert!(
            t0.elapsed() < Duration::from_secs(900) && !q.contains("DependencyNeverSatisfied"),
            "jobs after {:.0} s: {q}\n{}",
            t0.elapsed().as_secs_f64(),
            cluster.logs()
        );
        std::thread::sleep(Duration::from_millis(500));
    }
    let job_logs = || {
        let mut t = String::new();
        for e in std::fs::read_dir(out.join("slurm/logs")).into_iter().flatten().flatten() {
            t += &format!("--- {}\n{}\n", e.path().display(), std::fs::read_to_string(e.path()).unwrap_or_default());
        }
        t
    };
    assert!(out.join("sweep.md").is_file(), "no sweep.md after the jobs ended:\n{}", job_logs());
    assert_eq!(tables(&out), want, "Slurm vs in-process:\n{}", job_logs());
    for id in ["stage1", "ours_S1", "baseline_S1", "untrained_S1"] {
        assert!(out.join(format!("cells/{id}.json")).is_file(), "{id} has no record");
    }
    eprintln!(
        "slurm: the sweep's jobs ran and collected in {:.1} s (cluster start included)",
        t_all.elapsed().as_secs_f64()
    );
}

//! The `geoaware` command line.

use anyhow::Result;
use clap::{Parser, Subcommand};

mod cli;

#[derive(Parser)]
#[command(name = "geoaware", version, about = "Geometry-aware representation learning on wgpu")]
struct Cli {
    #[command(flatten)]
    gpu: cli::GpuFlags,
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Print the adapter, backend, driver and the limits that matter.
    Info,
    /// Check a dataset (the format of docs/dataset.md): reports
    /// every problem with its file and field; exits non-zero on any.
    Validate(cli::data::ValidateArgs),
    /// Benchmarks.
    Bench(cli::bench::BenchArgs),
    /// Train the novel-view-synthesis network (stage one); see docs/training.md.
    Train(cli::stage_one::TrainArgs),
    /// Novel-view PSNR / SSIM of a trained run on the held-out (or training)
    /// subjects, overall and over the person region, with three controls (the
    /// input view; the target camera's mean training image; the target's background).
    EvalNvs(cli::stage_one::EvalNvsArgs),
    /// Novel views of a crop from a trained run: rotations of its geometry
    /// latent, appearance swaps or blends, background swaps; one PNG per view,
    /// a contact sheet and a turntable GIF (see docs/novel_views.md).
    Render(cli::stage_one::RenderArgs),
    /// The geometry latent of a crop (N 3-D points) as a PLY point cloud.
    Latent(cli::stage_one::LatentArgs),
    /// A trained run as a small model folder to share or commit: its config,
    /// its weights without the optimizer's state, its result files; every
    /// command that reads a run reads it (see docs/training.md, "Exporting a model").
    Export(cli::stage_one::ExportArgs),
    /// The viewer: a local web page onto a trained run (turn the person,
    /// swap the appearance and the background, see the latent and the pose);
    /// see docs/viewer.md.
    Serve(cli::serve::ServeArgs),
    /// Stage two: train the pose MLP on a run's frozen encoder from a label
    /// subset (or, with --baseline, the same encoder + MLP end to end on the
    /// labelled images only); see docs/pose.md.
    TrainPose(cli::stage_two::TrainPoseArgs),
    /// MPJPE, N-MPJPE and P-MPJPE (mm): of a pose run on the held-out
    /// subjects (--pose), or of two .npy arrays F x 17 x 3 (--pred, --gt).
    Eval(cli::stage_two::EvalArgs),
    /// 3D poses of crops (PNG files or SUBJECT/SEQUENCE/CAMERA/FRAME) from a pose run.
    Predict(cli::stage_two::PredictArgs),
    /// Does a stage-one run's geometry latent contain the pose? A ridge probe
    /// fitted on the frozen latent of every labelled training image, evaluated
    /// on the held-out subjects; see docs/pose.md, "Probe".
    Probe(cli::stage_two::ProbeArgs),
    /// The label-budget sweep (ours and the baseline per budget; tables and the
    /// N-MPJPE plot of the paper's Fig. 4a) and, with --ablations, the rows of
    /// its Table 1; see docs/pose.md.
    Sweep(cli::stage_two::SweepArgs),
    /// The main job end to end on built-in data: render the studio data, train
    /// stage one (configs/demo.toml), train the pose MLP on 10% of S1, evaluate
    /// on S9 and S11, render novel views; prints a summary. Finished stages are
    /// skipped on a second call.
    Demo(cli::stage_two::DemoArgs),
    /// A line plot (PNG) of columns of a CSV table, e.g. the learning curve's
    /// curve.csv or the sweep's sweep.csv.
    Plot(cli::data::PlotArgs),
    /// Turn real footage into a dataset (see docs/import.md).
    Import(cli::data::ImportArgs),
    /// Render a synthetic multi-view dataset (see docs/studio.md).
    Studio(cli::data::StudioArgs),
}

fn main() {
    // Every error exits with status 1, a mistyped argument included; help
    // and --version exit 0.
    let cli = match Cli::try_parse() {
        Ok(c) => c,
        Err(e) if e.use_stderr() => {
            let _ = e.print();
            std::process::exit(1);
        }
        Err(e) => e.exit(),
    };
    if let Err(e) = run(cli) {
        eprintln!("error: {}", error_text(&e));
        std::process::exit(1);
    }
}

/// The error and its causes on one line, leaving out a cause whose text the
/// line already holds (an error that quotes its source would say it twice).
fn error_text(e: &anyhow::Error) -> String {
    let mut text = e.to_string();
    for cause in e.chain().skip(1) {
        let c = cause.to_string();
        if !text.contains(&c) {
            text.push_str(": ");
            text.push_str(&c);
        }
    }
    text
}

fn run(cli: Cli) -> Result<()> {
    let req = cli.gpu.request()?;
    match cli.cmd {
        Cmd::Info => cli::bench::info(&req),
        Cmd::Bench(a) => cli::bench::bench(a, &req),
        Cmd::Validate(a) => cli::data::validate(a),
        Cmd::Train(a) => cli::stage_one::train(a, &req),
        Cmd::EvalNvs(a) => cli::stage_one::eval_nvs(a, &req),
        Cmd::Render(a) => cli::stage_one::render(a, &req),
        Cmd::Latent(a) => cli::stage_one::latent(a, &req),
        Cmd::Export(a) => cli::stage_one::export(a, &req),
        Cmd::Serve(a) => cli::serve::serve(a, &req),
        Cmd::TrainPose(a) => cli::stage_two::train_pose(a, &req),
        Cmd::Eval(a) => cli::stage_two::eval(a, &req),
        Cmd::Predict(a) => cli::stage_two::predict(a, &req),
        Cmd::Probe(a) => cli::stage_two::probe(a, &req),
        Cmd::Sweep(a) => cli::stage_two::sweep(a, &req),
        Cmd::Demo(a) => cli::stage_two::demo(a, &req),
        Cmd::Plot(a) => cli::data::plot(a),
        Cmd::Import(a) => cli::data::import(a),
        Cmd::Studio(a) => cli::data::studio(a, &req),
    }
}

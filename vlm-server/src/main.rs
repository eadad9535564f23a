//! `vlm-server`: the visual localization module: ArUco markers in overhead camera
//! frames to floor poses on `<ns>/vlm/robot/<id>/pose` and `<ns>/vlm/obstacle/<id>/pose`.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use anyhow::Context;
use clap::{Args, Parser, Subcommand};
use socioform_core::scenario::{CameraEntry, CameraSpec};
use socioform_vision::layout::Layout;
use socioform_vision::roi::FinderParams;
use vlm_server::source::Source;
use vlm_server::{calibration, run, Pipeline};

#[derive(Parser)]
#[command(
    name = "vlm-server",
    version,
    about = "socioform vlm-server: the visual localization module: ArUco markers in overhead camera frames to floor poses",
    args_conflicts_with_subcommands = true
)]
struct Cli {
    #[command(subcommand)]
    command: Option<Command>,
    #[command(flatten)]
    run: RunArgs,
}

#[derive(Subcommand)]
enum Command {
    /// The pipeline on N rendered frames of a known scene with moving robots: one
    /// JSON line per resolution (accuracy, detection rate, false positives, time
    /// per frame beside the bare aruco::detect_markers baseline)
    Bench {
        /// Frames per resolution
        #[arg(long, default_value_t = 200)]
        frames: usize,
        /// Resolutions, comma separated; the first is the default camera's
        #[arg(long, value_delimiter = ',', default_value = "1280x720,640x480")]
        resolutions: Vec<String>,
        /// The camera (a scenario or calibration file's [camera]); default: the
        /// default camera
        #[arg(long)]
        camera: Option<PathBuf>,
        /// Seed of the sensor noise
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Stamp seconds between whole-frame searches (0: every frame whole)
        #[arg(long, value_name = "SECONDS", default_value_t = 1.0)]
        full_scan_every: f64,
    },
}

#[derive(Args)]
struct RunArgs {
    /// Scenario file: which marker each robot and obstacle wears, and the camera
    /// ([camera]); without it every marker is the robot of the same id
    #[arg(long, value_name = "FILE")]
    scenario: Option<PathBuf>,
    /// Calibration file: [camera] (replaces the scenario's) and optional
    /// [[reference]] floor markers that give the camera's pose
    #[arg(long, value_name = "FILE")]
    calibration: Option<PathBuf>,
    /// Where frames come from: zenoh (<ns>/sim/camera), v4l2:/dev/videoN, file:PATH, images:DIR
    #[arg(long, default_value = "zenoh")]
    source: Source,
    /// Frames per second of an images: source
    #[arg(long, default_value_t = 10.0)]
    fps: f64,
    /// Write annotated frames (markers outlined, ids and floor poses) into DIR
    #[arg(long, value_name = "DIR")]
    debug_out: Option<PathBuf>,
    /// With --debug-out: write every N-th frame
    #[arg(long, value_name = "N", default_value_t = 1)]
    debug_every: u64,
    /// Stamp seconds between whole-frame searches; in between only windows around
    /// each marker's predicted place are searched (0: every frame whole)
    #[arg(long, value_name = "SECONDS", default_value_t = 1.0)]
    full_scan_every: f64,
    /// Seconds between status lines (frames, poses, what was dropped)
    #[arg(long, default_value_t = 5.0)]
    status_every: f64,
    #[command(flatten)]
    zenoh: socioform_net::ZenohArgs,
}

fn camera_from(path: &std::path::Path) -> anyhow::Result<CameraSpec> {
    #[derive(serde::Deserialize)]
    struct OnlyCamera {
        camera: Option<CameraEntry>,
    }
    let text = std::fs::read_to_string(path).with_context(|| format!("read {}", path.display()))?;
    let table: toml::Table = text
        .parse()
        .with_context(|| format!("{} is not TOML", path.display()))?;
    let c: OnlyCamera = toml::Value::Table(table)
        .try_into()
        .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
    c.camera
        .unwrap_or_default()
        .check()
        .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))
}

fn search_params(full_scan_every: f64) -> anyhow::Result<FinderParams> {
    anyhow::ensure!(
        full_scan_every.is_finite() && (0.0..=3600.0).contains(&full_scan_every),
        "--full-scan-every must be a number of seconds in [0, 3600]"
    );
    Ok(FinderParams {
        full_scan_every_s: full_scan_every,
        ..FinderParams::default()
    })
}

fn bench(
    frames: usize,
    resolutions: &[String],
    camera: Option<PathBuf>,
    seed: u64,
    full_scan_every: f64,
) -> anyhow::Result<()> {
    let search = search_params(full_scan_every)?;
    let spec = match camera {
        Some(p) => camera_from(&p)?,
        None => CameraEntry::default().check()?,
    };
    for r in resolutions {
        let (w, h) = r
            .split_once('x')
            .and_then(|(w, h)| Some((w.parse::<u32>().ok()?, h.parse::<u32>().ok()?)))
            .filter(|&(w, h)| (16..=8192).contains(&w) && (16..=8192).contains(&h))
            .with_context(|| format!("resolution `{r}`: expected WIDTHxHEIGHT, e.g. 1280x720"))?;
        let s = CameraSpec {
            camera: spec.camera.resized(w, h),
            ..spec
        };
        let line = socioform_vision::bench::bench_with(s, frames, seed, search)?;
        socioform_net::cli::print_out(&format!("{}\n", serde_json::to_string(&line)?));
    }
    Ok(())
}

fn serve(a: RunArgs) -> Result<(), ExitCode> {
    let scenario = match &a.scenario {
        Some(p) => Some(socioform_net::cli::load_scenario(p)?),
        None => None,
    };
    let cal = match &a.calibration {
        Some(p) => Some(calibration::load(p).map_err(|e| {
            eprintln!("error: {e:#}");
            ExitCode::from(2)
        })?),
        None => None,
    };
    let spec = match (&cal, &scenario) {
        (Some(c), _) => c.spec,
        (None, Some(s)) => s.camera,
        (None, None) => CameraEntry::default().check().map_err(|e| {
            eprintln!("error: {e}");
            ExitCode::from(2)
        })?,
    };
    let refs = cal
        .as_ref()
        .map(|c| c.references.clone())
        .unwrap_or_default();
    let layout = scenario
        .as_ref()
        .map_or_else(Layout::every_marker_a_robot, Layout::from_scenario)
        .with_references(&refs);
    if !(a.fps.is_finite() && a.fps > 0.0 && a.status_every.is_finite() && a.status_every > 0.0) {
        eprintln!("error: --fps and --status-every must be positive numbers");
        return Err(ExitCode::from(2));
    }
    let search = search_params(a.full_scan_every).map_err(|e| {
        eprintln!("error: {e}");
        ExitCode::from(2)
    })?;
    let reference_size = cal.as_ref().map_or(spec.marker_size, |c| c.reference_size);
    let result = (|| {
        let mut pipeline = Pipeline::new(spec, layout, !refs.is_empty(), reference_size)?;
        pipeline.set_search(search);
        let opts = run::Options {
            source: a.source,
            fps: a.fps,
            debug_out: a.debug_out,
            debug_every: a.debug_every,
            status_every: Duration::from_secs_f64(a.status_every),
        };
        let rt = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(2)
            .enable_all()
            .build()
            .context("start the async runtime")?;
        let summary = rt.block_on(async {
            let stop = socioform_net::shutdown::listen();
            socioform_net::cli::with_session(&a.zenoh, &stop, |bus, keys, stopped| {
                run::run(bus, keys, pipeline, opts, stopped)
            })
            .await
        })?;
        socioform_net::cli::print_out(&format!("{}\n", serde_json::to_string(&summary)?));
        Ok(())
    })();
    match socioform_net::cli::exit(result) {
        c if c == ExitCode::SUCCESS => Ok(()),
        c => Err(c),
    }
}

fn main() -> ExitCode {
    socioform_net::cli::init_logging();
    let cli = Cli::parse();
    match cli.command {
        Some(Command::Bench {
            frames,
            resolutions,
            camera,
            seed,
            full_scan_every,
        }) => socioform_net::cli::exit(bench(frames, &resolutions, camera, seed, full_scan_every)),
        None => match serve(cli.run) {
            Ok(()) => ExitCode::SUCCESS,
            Err(c) => c,
        },
    }
}

//! The command line (clap derive). A flag shares its name with its config field.

use std::path::PathBuf;

use clap::{Args, Parser, Subcommand};

use crate::bounds::Bounds;
use crate::camera::spec::CameraSpec;
use crate::fiducial;
use crate::pose::ambiguity::AmbiguityRule;
use crate::sim::link::LatencyProfile;
use crate::sim::synthetic::SyntheticPad;
use crate::vehicle;
use crate::vehicle::mavlink::address::Address;
use crate::vehicle::mavlink::autopilot::{Autopilot, GimbalProtocol};

/// Finds a fiducial-marked landing pad, tracks it with a gimbal camera and lands on it.
#[derive(Debug, Parser)]
#[command(name = "fiducial-lander", version, about, long_about = None)]
pub struct Cli {
    /// More log output on stderr (-v: debug, -vv: trace). RUST_LOG overrides.
    #[arg(short, long, action = clap::ArgAction::Count, global = true)]
    pub verbose: u8,
    /// Only warnings and errors on stderr.
    #[arg(short, long, global = true)]
    pub quiet: bool,
    /// What to do.
    #[command(subcommand)]
    pub command: CommandArgs,
}

/// The subcommands.
// Parsed once per run: the size of the `fly` flags does not matter.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Subcommand)]
pub enum CommandArgs {
    /// Fly one landing (the built-in simulator unless a vehicle is named).
    Fly(FlyArgs),
    /// The paper's experiment: many landings per fiducial system, the pad turned 18 deg clockwise
    /// after each, results beside the paper's.
    Experiment(ExperimentArgs),
    /// Write a printable pad (SVG, PDF or PNG by the file's extension) at exact physical scale.
    Pad(PadArgs),
    /// Detect the markers and the pad in images (videos with `--features opencv`): one JSON line
    /// per frame.
    Detect(DetectArgs),
    /// Calibrate a camera from chessboard images: writes the ROS camera_calibration YAML that
    /// `--camera-calibration` reads (feature `opencv`).
    Calibrate(CalibrateArgs),
    /// Measure the loop's frame-to-command latency (detect, pose, filter, controller, command
    /// out; rendering excluded) over simulated landings, one thread: p50 and p99 per system.
    Bench(BenchArgs),
}

/// `bench`: the loop's frame-to-command latency, per system.
#[derive(Debug, Clone, Args)]
pub struct BenchArgs {
    /// `all` (the paper's five systems) or one system.
    #[arg(long, value_name = "all|MARKER", default_value = "all", value_parser = parse_selection)]
    pub marker: MarkerSelection,
    /// Landings per system, flown one after another (seeds `seed`, `seed + 1`, ...).
    #[arg(long, default_value_t = 1)]
    pub landings: u32,
    /// The simulated camera link's latency profile: its image pipeline makes the frames.
    #[arg(long, value_enum, default_value_t = LatencyProfile::Paper)]
    pub latency: LatencyProfile,
    /// The first landing's seed.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Print one JSON object instead of the table.
    #[arg(long)]
    pub json: bool,
}

/// `calibrate`: the camera model from images of a printed chessboard.
#[derive(Debug, Clone, Args)]
pub struct CalibrateArgs {
    /// Inner corners of the board, COLSxROWS (a board of 10x7 squares has 9x6).
    #[arg(long, value_name = "COLSxROWS", value_parser = BoardSize::parse)]
    pub board: BoardSize,
    /// Side of one printed square, metres.
    #[arg(long = "square", value_name = "METRES", value_parser = |s: &str| SQUARE_M.parse(s))]
    pub square_m: f64,
    /// The YAML to write (default: stdout).
    #[arg(long, value_name = "FILE")]
    pub out: Option<PathBuf>,
    /// The chessboard images (PNG, JPEG, WebP, PNM), all from one camera at one size.
    #[arg(value_name = "IMAGES", required = true)]
    pub images: Vec<PathBuf>,
}

/// A chessboard's inner-corner grid.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct BoardSize {
    /// Inner corners along a row.
    pub cols: u32,
    /// Inner corners along a column.
    pub rows: u32,
}

impl BoardSize {
    /// Parses `COLSxROWS`; OpenCV needs at least 3 inner corners each way.
    ///
    /// # Errors
    /// Not two whole numbers of 3 to 100 joined by `x`.
    pub fn parse(s: &str) -> Result<BoardSize, String> {
        let bad = || format!("{s:?} is not COLSxROWS inner corners, each 3..=100 (e.g. 9x6)");
        let (c, r) = s.split_once('x').ok_or_else(bad)?;
        let n = |v: &str| v.parse::<u32>().ok().filter(|n| (3..=100).contains(n));
        match (n(c), n(r)) {
            (Some(cols), Some(rows)) => Ok(BoardSize { cols, rows }),
            _ => Err(bad()),
        }
    }
}

/// `pad`: a printable landing pad, the very drawing the simulator renders.
#[derive(Debug, Clone, Args)]
pub struct PadArgs {
    /// The fiducial system to draw.
    #[arg(long, value_enum)]
    pub marker: fiducial::Kind,
    /// Side of the white pad at its widest, metres (the markers scale with it), 0.01 to 10.
    #[arg(long = "size", value_name = "METRES", default_value_t = crate::pad::DEFAULT_PAD_WIDTH_M, allow_negative_numbers = true, value_parser = |s: &str| PAD_SIZE_M.parse(s))]
    pub size_m: f64,
    /// Concentric tags (AprilTag 48h12 and 24h10 only; default: the system's flying pad), 1 to
    /// 8, and only as many as keep the innermost tag at least 5 mm wide.
    #[arg(long, value_name = "N", value_parser = |s: &str| NESTING_LEVELS.parse(s))]
    pub nesting_levels: Option<u32>,
    /// PNG resolution, dots per inch, 1 to 2400.
    #[arg(long, default_value_t = 300.0, allow_negative_numbers = true, value_parser = |s: &str| DPI.parse(s))]
    pub dpi: f64,
    /// The file to write: .svg, .pdf or .png.
    #[arg(long, value_name = "FILE")]
    pub out: PathBuf,
}

/// `detect`: the markers and the pad in images (videos with the `opencv` feature), one JSON line
/// per frame on stdout (the fields: README, `## detect`).
#[derive(Debug, Clone, Args)]
pub struct DetectArgs {
    /// The fiducial system on the pad.
    #[arg(long, value_enum)]
    pub marker: fiducial::Kind,
    /// The camera's calibration (ROS ost.yaml). Without it: the Spark's field of view at the
    /// first image's size, a guess.
    #[arg(long, value_name = "FILE")]
    pub camera_calibration: Option<PathBuf>,
    /// Side of the white pad at its widest, metres (the markers scale with it, as `pad --size`).
    #[arg(long = "size", value_name = "METRES", default_value_t = crate::pad::DEFAULT_PAD_WIDTH_M, allow_negative_numbers = true, value_parser = |s: &str| PAD_SIZE_M.parse(s))]
    pub size_m: f64,
    /// Write each frame as a PNG with the detections drawn into this directory.
    #[arg(long, value_name = "DIR")]
    pub annotate: Option<PathBuf>,
    /// Image files, directories (their images in name order), glob patterns, or videos
    /// (.mp4 .avi .mkv .mov; feature `opencv`).
    #[arg(value_name = "INPUT", required = true)]
    pub inputs: Vec<String>,
}

/// `fly`: one landing.
#[derive(Debug, Clone, Args)]
pub struct FlyArgs {
    /// The vehicle backend.
    #[arg(long, value_enum, default_value_t = vehicle::Kind::Sim)]
    pub backend: vehicle::Kind,
    /// The fiducial system on the pad.
    #[arg(long, value_enum, default_value_t = fiducial::Kind::AprilTag48h12)]
    pub marker: fiducial::Kind,
    /// Seeds the simulation (render noise, link, wind, sensors).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// The pad's yaw, degrees clockwise from facing away from the drone, -360 to 360.
    #[arg(
        long = "pad-yaw",
        value_name = "DEG",
        default_value_t = 0.0,
        allow_negative_numbers = true,
        value_parser = |s: &str| PAD_YAW_DEG.parse(s)
    )]
    pub pad_yaw_deg: f64,
    /// Planar distance from the start to the pad, metres, above 0 and up to 10.
    #[arg(long = "start-distance", value_name = "M", default_value_t = 2.5, allow_negative_numbers = true, value_parser = |s: &str| START_DISTANCE_M.parse(s))]
    pub start_distance_m: f64,
    /// The simulated camera link's latency profile.
    #[arg(long, value_enum, default_value_t = LatencyProfile::Paper)]
    pub latency: LatencyProfile,
    /// The simulated wind.
    #[command(flatten)]
    pub wind: WindArg,
    /// How ambiguous marker orientations are resolved.
    #[arg(long, value_enum, default_value_t = AmbiguityRule::Auto)]
    pub ambiguity: AmbiguityRule,
    /// Ignore the camera attitude the vehicle reports (the paper's level-pad-only pipeline).
    #[arg(long)]
    pub no_camera_attitude: bool,
    /// Height above the pad at which the vehicle's own landing takes over, metres, above 0 and
    /// up to 2, and below the takeoff height (default: per marker).
    #[arg(
        long = "commit-height-m",
        value_name = "M",
        allow_negative_numbers = true,
        value_parser = |s: &str| crate::control::profile::COMMIT_HEIGHT_M.parse(s)
    )]
    pub commit_height_m: Option<f64>,
    /// A camera calibration (ROS ost.yaml) for the simulated camera instead of the DJI Spark's.
    #[arg(long, value_name = "FILE")]
    pub camera_calibration: Option<PathBuf>,
    /// A TOML settings file: the `[control]` and `[loop]` tables (docs/phases.md), the
    /// `[mavlink]` and `[dji_link]` tables (README) and the `[apriltag]` table
    /// (docs/benchmarks.md).
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Write per-tick records (frames.csv) and plots into this directory.
    #[arg(long, value_name = "DIR")]
    pub log: Option<PathBuf>,
    /// Print one JSON object with the outcome on stdout.
    #[arg(long)]
    pub json: bool,
    /// The autopilot's address (`--backend mavlink`): udpin:IP:PORT, udpout:HOST:PORT,
    /// tcpout:HOST:PORT, tcpin:IP:PORT or serial:DEVICE:BAUD.
    #[arg(long, value_name = "ADDRESS", value_parser = parse_address)]
    pub connect: Option<Address>,
    /// The autopilot's firmware (`--backend mavlink`).
    #[arg(long, value_enum, default_value_t = Autopilot::Ardupilot)]
    pub autopilot: Autopilot,
    /// How the gimbal's tilt is commanded (`--backend mavlink`).
    #[arg(long, value_enum, default_value_t = GimbalProtocol::Auto)]
    pub gimbal_protocol: GimbalProtocol,
    /// The camera of `--backend mavlink`: `synthetic` renders frames from the vehicle's
    /// reported pose (a SITL); `images:DIR_OR_GLOB[@FPS]` plays an image sequence; with the
    /// `opencv` feature, `v4l2:/dev/videoN[:WxH[@FPS]]`, `gst:PIPELINE`, `rtsp://...`,
    /// `file:VIDEO` (docs/camera.md).
    #[arg(long, value_name = "SPEC", value_parser = CameraSpec::parse)]
    pub camera: Option<CameraSpec>,
    /// The synthetic camera's pad in the autopilot's local frame: metres north and east of
    /// home, and its top edge's direction in degrees clockwise from north.
    #[arg(long, value_name = "NORTH,EAST,YAW", value_parser = SyntheticPad::parse, allow_hyphen_values = true)]
    pub synthetic_pad: Option<SyntheticPad>,
    /// Fault injection for tests: the synthetic camera hangs this many seconds after its
    /// first frame, as a stuck camera driver would.
    #[arg(long, value_name = "S", value_parser = |s: &str| HANG_AFTER_S.parse(s))]
    pub synthetic_hang_after: Option<f64>,
    /// The address the DJI app link listens on (`--backend dji`): 0.0.0.0 for a phone on the
    /// LAN (the link has no authentication: use an isolated network).
    #[arg(long, value_name = "IP")]
    pub listen: Option<std::net::IpAddr>,
    /// Fly the built-in simulator's drone through a double of the DJI app over loopback TCP
    /// (`--backend dji`); it is not the app.
    #[arg(long)]
    pub phone_double: bool,
    /// Write every image the DJI app sends into this directory, as it came (WebP), to calibrate
    /// the camera on the images as received (`--backend dji`).
    #[arg(long, value_name = "DIR")]
    pub save_frames: Option<PathBuf>,
    /// Record the whole MAVLink session, both directions, into this tlog (MAVProxy's and
    /// QGroundControl's format).
    #[arg(long, value_name = "FILE")]
    pub tlog: Option<PathBuf>,
}

impl FlyArgs {
    /// A landing in the built-in simulator with every other flag at its default.
    pub fn simulated(marker: fiducial::Kind, seed: u64, latency: LatencyProfile) -> FlyArgs {
        FlyArgs {
            backend: vehicle::Kind::Sim,
            marker,
            seed,
            pad_yaw_deg: 0.0,
            start_distance_m: 2.5,
            latency,
            wind: WindArg { wind_mps: 0.0 },
            ambiguity: AmbiguityRule::Auto,
            no_camera_attitude: false,
            commit_height_m: None,
            camera_calibration: None,
            config: None,
            log: None,
            json: false,
            connect: None,
            autopilot: Autopilot::Ardupilot,
            gimbal_protocol: GimbalProtocol::Auto,
            camera: None,
            synthetic_pad: None,
            synthetic_hang_after: None,
            tlog: None,
            listen: None,
            phone_double: false,
            save_frames: None,
        }
    }
}

/// Largest `--wind-mps`, m/s: well beyond what a small quadcopter flies in, so a larger value is
/// a typo rather than an experiment.
pub const MAX_WIND_MPS: f64 = 15.0;
/// `--wind-mps`, m/s.
pub const WIND_MPS: Bounds<f64> = Bounds::new(0.0, MAX_WIND_MPS, "m/s");
/// `--start-distance`, m: beyond 10 m the 0.30 m outer tag spans under 17 px in the Spark's
/// 81.9 deg, 960 px view from the 1.2 m search height, too few to decode.
pub const START_DISTANCE_M: Bounds<f64> = Bounds::above(0.0, 10.0, "m");
/// `--pad-yaw`, deg: one turn either way; more is a typo.
pub const PAD_YAW_DEG: Bounds<f64> = Bounds::new(-360.0, 360.0, "deg");
/// `pad --size` and `detect --size`, m: from a 1 cm test print to a 10 m ground marking.
pub const PAD_SIZE_M: Bounds<f64> = Bounds::new(0.01, 10.0, "m");
/// `pad --dpi`: 2400 dpi is the finest common printer resolution; the PNG pixel cap
/// (`pad::export::MAX_PNG_PIXELS`) limits size times dpi further.
pub const DPI: Bounds<f64> = Bounds::new(1.0, 2400.0, "dpi");
/// `pad --nesting-levels`: 8 levels shrink a tag 5^7 times; the physical bound (the innermost
/// tag at least `cli::pad::MIN_TAG_SIZE_M`) refuses most of these first.
pub const NESTING_LEVELS: Bounds<u32> = Bounds::new(1, 8, "");
/// `experiment --landings`: 5 times the paper's 20. Every landing's records stay in memory until
/// the figures are drawn, about 440 bytes a tick: 0.4 MB for a 46 s landing, 2.6 MB for one that
/// gives up at 300 s (6000 ticks at 20 Hz), so 1000 flights stay under 2.6 GB.
pub const LANDINGS: Bounds<u32> = Bounds::new(1, 100, "");
/// `experiment --jobs`: threads; more than this only adds contention.
pub const JOBS: Bounds<usize> = Bounds::new(1, 256, "");
/// `calibrate --square`, m: a 1 mm to 1 m chessboard square.
pub const SQUARE_M: Bounds<f64> = Bounds::new(0.001, 1.0, "m");
/// `--synthetic-hang-after`, s: within the simulator's flight-time limit scale (1 hour).
pub const HANG_AFTER_S: Bounds<f64> = Bounds::new(0.0, 3600.0, "s");

/// `--wind-mps`, shared by `fly` and `experiment`.
#[derive(Debug, Clone, Copy, Args)]
pub struct WindArg {
    /// Steady wind speed from the west (blowing east), 0 to 15 m/s, read as the wind at 20 ft;
    /// gusts from the low-altitude Dryden model (about 20 % of it, correlation L_u(h) / V).
    #[arg(
        long = "wind-mps",
        value_name = "MPS",
        default_value_t = 0.0,
        allow_negative_numbers = true,
        value_parser = |s: &str| WIND_MPS.parse(s)
    )]
    pub wind_mps: f64,
}

fn parse_address(s: &str) -> Result<Address, String> {
    Address::parse(s).map_err(|e| e.to_string())
}

/// Which systems an experiment flies.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MarkerSelection {
    /// The paper's five systems.
    All,
    /// One system.
    One(fiducial::Kind),
}

impl MarkerSelection {
    /// The paper's five systems, in its table's order.
    pub const PAPER_SYSTEMS: [fiducial::Kind; 5] = [
        fiducial::Kind::AprilTag48h12,
        fiducial::Kind::AprilTag24h10,
        fiducial::Kind::WhycodeOrig,
        fiducial::Kind::WhycodeEllipse,
        fiducial::Kind::WhycodeMulti,
    ];

    /// The systems selected.
    pub fn kinds(self) -> Vec<fiducial::Kind> {
        match self {
            MarkerSelection::All => Self::PAPER_SYSTEMS.to_vec(),
            MarkerSelection::One(k) => vec![k],
        }
    }
}

fn parse_selection(s: &str) -> Result<MarkerSelection, String> {
    if s == "all" {
        return Ok(MarkerSelection::All);
    }
    <fiducial::Kind as clap::ValueEnum>::from_str(s, false)
        .map(MarkerSelection::One)
        .map_err(|_| {
            let names: Vec<String> = <fiducial::Kind as clap::ValueEnum>::value_variants()
                .iter()
                .filter_map(|k| {
                    clap::ValueEnum::to_possible_value(k).map(|v| v.get_name().to_string())
                })
                .collect();
            format!("no fiducial system {s:?}; choose all, {}", names.join(", "))
        })
}

/// The pipelines an experiment compares.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Pipelines {
    /// This project's pipeline and the paper's, side by side on the same seeds.
    Both,
    /// This project's pipeline only.
    Ours,
    /// The paper's pipeline only: the level-pad rule without the camera attitude, and the
    /// detector's own choice between the two pose candidates.
    Paper,
}

/// `experiment`: method.md §3 for one or all systems.
#[derive(Debug, Clone, Args)]
pub struct ExperimentArgs {
    /// `all` (the paper's five systems) or one system.
    #[arg(long, value_name = "all|MARKER", default_value = "all", value_parser = parse_selection)]
    pub marker: MarkerSelection,
    /// Landings per system, 1 to 100; the pad turns 18 deg clockwise after each.
    #[arg(long, default_value_t = 20, value_parser = |s: &str| LANDINGS.parse(s))]
    pub landings: u32,
    /// The simulated camera link's latency profile.
    #[arg(long, value_enum, default_value_t = LatencyProfile::Paper)]
    pub latency: LatencyProfile,
    /// Landing i uses seed `seed + i` (the same seeds for every system); `seed + landings - 1`
    /// must fit in 64 bits.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Planar distance from the start to the pad, metres, above 0 and up to 10.
    #[arg(long = "start-distance", value_name = "M", default_value_t = 2.5, allow_negative_numbers = true, value_parser = |s: &str| START_DISTANCE_M.parse(s))]
    pub start_distance_m: f64,
    /// The simulated wind.
    #[command(flatten)]
    pub wind: WindArg,
    /// How ambiguous marker orientations are resolved.
    #[arg(long, value_enum, default_value_t = AmbiguityRule::Auto)]
    pub ambiguity: AmbiguityRule,
    /// Ignore the camera attitude the vehicle reports (the paper's level-pad-only pipeline).
    #[arg(long)]
    pub no_camera_attitude: bool,
    /// Which pipelines fly: `both` (ours, as `--ambiguity` and `--no-camera-attitude` say, and
    /// the paper's, on the same seeds), `ours` or `paper`.
    #[arg(long, value_enum, default_value_t = Pipelines::Both)]
    pub pipeline: Pipelines,
    /// Landings flown at once, 1 to 256 (default: the number of cores). Results do not depend
    /// on it.
    #[arg(long, value_parser = |s: &str| JOBS.parse(s))]
    pub jobs: Option<usize>,
    /// Write per-landing records and the paper's figures into this directory; each landing is
    /// stored as it ends, so a stopped experiment keeps the landings it finished.
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Go on with the experiment stored in `--out`: fly only the landings it lacks (the
    /// arguments must be those it was started with), then write the results of them all.
    #[arg(long, requires = "out")]
    pub resume: bool,
    /// Print one JSON object with the results on stdout instead of the table.
    #[arg(long)]
    pub json: bool,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wind_outside_0_to_15_mps_is_refused_naming_the_range() {
        for sub in ["fly", "experiment"] {
            let parse = |v: &str| Cli::try_parse_from(["fiducial-lander", sub, "--wind-mps", v]);
            assert!(parse("3").is_ok() && parse("0").is_ok() && parse("15").is_ok());
            for bad in ["-1", "15.5", "NaN", "inf", "x"] {
                let e = parse(bad).expect_err(bad).to_string();
                assert!(e.contains("0 to 15 m/s"), "{sub} {bad}: {e}");
            }
        }
    }
}

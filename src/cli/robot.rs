//! `hoi robot`: one robot of a fleet over Zenoh, its flags and their checks.

use std::path::PathBuf;

use anyhow::Result;

use super::flags::at_least_one_u64;
use crate::config::Backend;
use crate::serve::robot::{self, Mode, RobotOptions};

#[derive(Debug, Clone, clap::Args)]
pub struct RobotArgs {
    /// The trained gcn-gru run.
    #[arg(long)]
    run: PathBuf,
    /// This robot's id (a robot of the model, e.g. r0).
    #[arg(long)]
    robot: String,
    /// Canonical rows (a file, or `-` for standard input); rows of other robots are skipped.
    #[cfg_attr(feature = "ros2", arg(long, required_unless_present = "ros2"))]
    #[cfg_attr(not(feature = "ros2"), arg(long, required = true))]
    input: Option<PathBuf>,
    /// Or this robot's view from ROS 2 topics (see docs/ros2.md).
    #[cfg(feature = "ros2")]
    #[command(flatten)]
    pub ros2: ViewArgs,
    /// The key space shared by one fleet: `hoi/<scene>/...`.
    #[arg(long, default_value = "factory")]
    scene: String,
    /// A zenoh configuration file (zenoh's JSON5 format); the options below override it.
    #[arg(long)]
    zenoh_config: Option<PathBuf>,
    /// A fleet folder from `hoi fleet certs`: mutual TLS with this robot's
    /// certificate (ROBOT.pem / ROBOT.key, the fleet's ca.pem), and access
    /// control that lets each peer publish only as the robot its certificate
    /// names. Endpoints are then tls/ADDRESS.
    #[arg(long, value_name = "DIR")]
    tls: Option<PathBuf>,
    /// Allow links off this machine without TLS (anyone who can reach the
    /// port can then join the fleet and vote).
    #[arg(long)]
    insecure: bool,
    /// How this robot joins the fleet (zenoh's session modes).
    #[arg(long, value_enum, default_value = "peer")]
    mode: Mode,
    /// Endpoints to listen on, as PROTOCOL/ADDRESS [default: tcp/127.0.0.1:0, loopback only].
    #[arg(long, value_name = "ENDPOINT", value_parser = endpoint)]
    listen: Vec<String>,
    /// Endpoints of other robots (or a router) to connect to, as PROTOCOL/ADDRESS.
    #[arg(long, value_name = "ENDPOINT", value_parser = endpoint)]
    connect: Vec<String>,
    /// A robot silent for this long is missing (masked) until heard again.
    #[arg(long, default_value_t = 500, value_parser = at_least_one_u64)]
    timeout_ms: u64,
    /// Before the first frame, wait up to this long to hear every other robot.
    #[arg(long, default_value_t = 5000)]
    startup_ms: u64,
    /// A robot more than this many frames behind is not waited for (one that
    /// restarted and replays older frames); it counts again once it catches up.
    #[arg(long, default_value_t = 90)]
    max_lag_frames: u64,
    /// A message stamped further than this from this robot's clock is a
    /// replay (recorded traffic sent again) or a sender whose clock is off,
    /// and is dropped (counted as `stale`): keep the fleet's clocks in step
    /// (NTP, chrony) within it.
    #[arg(long, default_value_t = 30_000, value_parser = at_least_one_u64)]
    max_clock_skew_ms: u64,
    /// With `--input -`: end the frame being read once no byte has arrived
    /// for this long, for a source that cannot end frames with an empty line.
    #[arg(long, value_name = "MS", value_parser = at_least_one_u64)]
    graph_timeout_ms: Option<u64>,
    /// Replay at this many frames per second (0 = as fast as rows come; at most 1000).
    #[arg(long, default_value_t = 0.0, value_parser = frames_per_second)]
    fps: f64,
    /// Which checkpoint: best, last, or a checkpoint file.
    #[arg(long, default_value = "best", value_name = "best|last|FILE")]
    checkpoint: String,
    #[arg(long, value_enum, default_value = "flex")]
    device: Backend,
}

#[cfg(feature = "ros2")]
#[derive(clap::Args, Debug, Clone, Default)]
pub struct ViewArgs {
    /// Take this robot's view from ROS 2 topics instead of --input: detections
    /// on --detections-topic, the pose on --pose-topic.
    #[arg(long = "ros2", id = "ros2", conflicts_with = "input")]
    pub enabled: bool,
    #[command(flatten)]
    pub node: super::ros2::NodeArgs,
    /// std_msgs/Float32MultiArray pose topic [config: ros2.pose_topic].
    #[arg(long)]
    pose_topic: Option<String>,
    /// The sample (sequence) name the frames are answered under.
    #[arg(long, default_value = "ros2")]
    sample: String,
    /// Frames per second of the model's frame numbers: frame = stamp × rate.
    #[arg(long, default_value_t = 30.0, value_parser = positive_rate)]
    frame_rate: f64,
    /// Publish each consensus answer as a vision_msgs/Classification on this
    /// topic (stamped frame ÷ --frame-rate, frame_id the sample), with or
    /// without --ros2: what a robot's planner reads instead of stdout.
    #[arg(long, value_name = "TOPIC")]
    pub answer_topic: Option<String>,
}

#[cfg(feature = "ros2")]
impl From<ViewArgs> for crate::ros2::view::ViewOptions {
    fn from(a: ViewArgs) -> Self {
        Self {
            enabled: a.enabled,
            node: a.node.into(),
            pose_topic: a.pose_topic,
            sample: a.sample,
            frame_rate: a.frame_rate,
            answer_topic: a.answer_topic,
        }
    }
}

/// zenoh's runtimes as `--tls` needs them: its RX, network and acceptor
/// tasks handed over to the TX runtime's one worker thread.
const ONE_ZENOH_THREAD: &str = "(rx: (handover: tx), net: (handover: tx), acc: (handover: tx))";

/// zenoh 1.10's TLS link polls one rustls connection from its RX and TX
/// runtimes' threads at once (eclipse-zenoh/zenoh#2557): now and then a write
/// fails with "handshake not complete" and the link goes silent until its
/// lease ends, or memory is corrupted and the process aborts. On one thread
/// the two are never polled at the same time. zenoh reads its runtimes from
/// `ZENOH_RUNTIME` once, at start-up, and setting a variable of this process
/// needs `unsafe` (which hoi forbids), so hoi runs itself again with it: an
/// exec, the same process id, standard streams and signals. A
/// `ZENOH_RUNTIME` the user set is left as it is.
#[cfg(unix)]
fn zenoh_on_one_thread() -> Result<()> {
    use std::os::unix::process::CommandExt as _;
    if std::env::var_os("ZENOH_RUNTIME").is_some() {
        return Ok(());
    }
    let error = std::process::Command::new(std::env::current_exe()?)
        .args(std::env::args_os().skip(1))
        .env("ZENOH_RUNTIME", ONE_ZENOH_THREAD)
        .exec();
    Err(anyhow::anyhow!(
        "cannot start hoi again with ZENOH_RUNTIME={ONE_ZENOH_THREAD:?} (for --tls): {error}"
    ))
}

pub fn run(a: RobotArgs) -> Result<()> {
    #[cfg(unix)]
    if a.tls.is_some() {
        zenoh_on_one_thread()?;
    }
    let device = a.device;
    let opts = RobotOptions {
        run: a.run,
        robot: a.robot,
        input: a.input,
        #[cfg(feature = "ros2")]
        ros2: a.ros2.into(),
        scene: a.scene,
        zenoh_config: a.zenoh_config,
        tls: a.tls,
        insecure: a.insecure,
        mode: a.mode,
        listen: a.listen,
        connect: a.connect,
        timeout_ms: a.timeout_ms,
        startup_ms: a.startup_ms,
        max_lag_frames: a.max_lag_frames,
        max_clock_skew_ms: a.max_clock_skew_ms,
        graph_timeout_ms: a.graph_timeout_ms,
        fps: a.fps,
        checkpoint: a.checkpoint,
    };
    robot::run(&opts, device)
}

/// A zenoh endpoint, `PROTOCOL/ADDRESS` (`tcp/127.0.0.1:7447`), checked here so
/// that a mistake is one plain line rather than zenoh's parser error.
fn endpoint(text: &str) -> Result<String, String> {
    const PROTOCOLS: [&str; 4] = ["tcp", "tls", "udp", "quic"];
    let example = "expected PROTOCOL/ADDRESS, such as tcp/127.0.0.1:7447";
    let Some((protocol, address)) = text.split_once('/') else {
        return Err(format!("{text:?}: no protocol: {example}"));
    };
    if !PROTOCOLS.contains(&protocol) {
        return Err(format!(
            "{text:?}: unknown protocol {protocol:?} (known: {}): {example}",
            PROTOCOLS.join(", ")
        ));
    }
    if address.is_empty() || address.contains(char::is_whitespace) {
        return Err(format!("{text:?}: no address: {example}"));
    }
    Ok(text.to_string())
}

/// `--fps`: 0 (as fast as rows come), or 0.01 to 1000 frames per second (a
/// frame period must be a duration: 1 / 1e-300 s is not).
fn frames_per_second(text: &str) -> Result<f64, String> {
    match text.parse::<f64>() {
        Ok(f) if f == 0.0 || (0.01..=1000.0).contains(&f) => Ok(f),
        _ => Err(format!(
            "{text:?}: expected 0 (as fast as rows come) or 0.01 to 1000 frames per second"
        )),
    }
}

/// `--frame-rate`: above 0, at most 10000 frames per second.
#[cfg(feature = "ros2")]
fn positive_rate(text: &str) -> Result<f64, String> {
    match text.parse::<f64>() {
        Ok(r) if r.is_finite() && r > 0.0 && r <= 10_000.0 => Ok(r),
        _ => Err(format!(
            "expected frames per second above 0 (at most 10000), found {text:?}"
        )),
    }
}

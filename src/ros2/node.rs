//! A ROS 2 node over DDS, with no ROS installation: `ros2-client` on RustDDS
//! (pure Rust), which speaks the RTPS wire protocol and ROS 2's topic and type
//! name mangling (`rt/<topic>`, `vision_msgs::msg::dds_::Detection3DArray_`),
//! so stock ROS 2 nodes with the default RMW (Fast DDS or Cyclone DDS) see it
//! as one of their own.
//!
//! Discovery stays on this machine when ROS 2's own switches say so
//! (`ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`, or `ROS_LOCALHOST_ONLY=1` of
//! Humble) or `--localhost-only` does: the participant then advertises and
//! multicasts on the loopback interface only, and finds peers by unicast at
//! 127.0.0.1. That is discovery, not a firewall: RustDDS still binds its
//! unicast sockets on every interface, so a participant elsewhere that knows
//! the port can reach it.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use anyhow::{Context as _, Result, bail};
use ros2_client::dds::rustdds::{DomainParticipantBuilder, Topic};
use ros2_client::qos::{self, History, WhenFull};
use ros2_client::{
    Context, MessageTypeName, Name, Node, NodeName, NodeOptions, Publisher, QosProfile,
    Subscription,
};
use serde::Serialize;
use serde::de::DeserializeOwned;

use super::{Reliability, Ros2Config};

/// The flags every ROS 2 command shares; each overrides its `[ros2]` key.
#[derive(clap::Args, Debug, Clone, Default)]
pub struct NodeArgs {
    /// The node's name [config: ros2.node].
    #[arg(long)]
    pub node: Option<String>,
    /// vision_msgs/Detection3DArray topic [config: ros2.detections_topic].
    #[arg(long)]
    pub detections_topic: Option<String>,
    /// DDS domain [config: ros2.domain_id; else ROS_DOMAIN_ID; else 0].
    #[arg(long)]
    pub domain_id: Option<u16>,
    /// QoS reliability of the subscriptions: best-effort matches every
    /// publisher, reliable only reliable ones; answers are published
    /// reliable [config: ros2.reliability, default best-effort].
    #[arg(long, value_enum)]
    pub reliability: Option<Reliability>,
    /// QoS history depth [config: ros2.depth].
    #[arg(long)]
    pub depth: Option<usize>,
    /// Discover peers on this machine only, as
    /// ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST (or ROS_LOCALHOST_ONLY=1) does.
    #[arg(long)]
    pub localhost_only: bool,
    /// ROS 2's own arguments after `--ros-args` (see [`super::ros_args`]),
    /// taken off the command line before clap reads it.
    #[arg(skip)]
    pub ros_args: super::ros_args::RosArgs,
}

impl NodeArgs {
    /// `config` with these flags over it, validated.
    pub fn over(&self, config: &Ros2Config) -> Result<Ros2Config> {
        config.validate()?;
        let mut c = config.clone();
        if let Some(v) = &self.node {
            c.node = v.clone();
        }
        if let Some(v) = &self.detections_topic {
            c.detections_topic = v.clone();
        }
        if self.domain_id.is_some() {
            c.domain_id = self.domain_id;
        }
        if let Some(v) = self.reliability {
            c.reliability = v;
        }
        if let Some(v) = self.depth {
            c.depth = v;
        }
        // The config's own values were checked where it was read; what fails
        // now came from a flag, so the message names the flag.
        c.validate()
            .map_err(|e| anyhow::anyhow!("{}", as_flag(&e.to_string())))?;
        Ok(c)
    }

    /// Whether discovery stays on this machine: the flag, or ROS 2's own
    /// environment switches. The switches hoi cannot honour are refused
    /// rather than ignored: `OFF` (no automatic discovery) and static peers.
    pub fn localhost_only(&self) -> Result<bool> {
        let range = std::env::var("ROS_AUTOMATIC_DISCOVERY_RANGE").unwrap_or_default();
        match range.as_str() {
            "" | "SYSTEM_DEFAULT" | "SUBNET" | "LOCALHOST" => {}
            "OFF" => bail!(
                "ROS_AUTOMATIC_DISCOVERY_RANGE=OFF: hoi's DDS node always discovers; use LOCALHOST to stay on this machine"
            ),
            other => bail!(
                "ROS_AUTOMATIC_DISCOVERY_RANGE={other:?}: expected SUBNET, LOCALHOST, OFF or SYSTEM_DEFAULT"
            ),
        }
        if std::env::var("ROS_STATIC_PEERS").is_ok_and(|v| !v.trim().is_empty()) {
            bail!(
                "ROS_STATIC_PEERS is set: hoi's DDS node does not take static peers; unset it (peers on this machine are found with --localhost-only)"
            );
        }
        Ok(self.localhost_only
            || range == "LOCALHOST"
            || std::env::var("ROS_LOCALHOST_ONLY").is_ok_and(|v| v == "1"))
    }
}

/// `ros2.detections_topic = …` as `--detections-topic = …`.
pub(crate) fn as_flag(message: &str) -> String {
    match message.strip_prefix("ros2.") {
        Some(rest) => {
            let (key, tail) = rest.split_at(rest.find(' ').unwrap_or(rest.len()));
            format!("--{}{tail}", key.replace('_', "-"))
        }
        None => message.to_string(),
    }
}

/// The domain: the config's, else `ROS_DOMAIN_ID`, else 0.
fn domain(config: &Ros2Config) -> Result<u16> {
    if let Some(id) = config.domain_id {
        return Ok(id);
    }
    match std::env::var("ROS_DOMAIN_ID") {
        Ok(v) if !v.trim().is_empty() => match v.trim().parse::<u16>() {
            Ok(id) if id <= 232 => Ok(id),
            _ => bail!("ROS_DOMAIN_ID = {v:?}: expected a domain from 0 to 232"),
        },
        _ => Ok(0),
    }
}

/// A running node: its DDS participant and the ROS graph bookkeeping
/// (`ros2 node list` shows it), spun on a thread of its own.
pub struct RosNode {
    pub node: Node,
    pub config: Ros2Config,
    /// The subscriptions [`watch_publishers`] looks after.
    watched: Arc<Mutex<Vec<Watched>>>,
}

/// How long a subscription may go without a publisher it can match before
/// it is said (a driver started a moment later is no news).
const SILENCE: Duration = Duration::from_secs(3);

/// A subscription as [`watch_publishers`] sees it.
struct Watched {
    /// The ROS name (`/detections`) and the DDS one (`rt/detections`).
    topic: String,
    dds_topic: String,
    reliability: Reliability,
    since: std::time::Instant,
    /// Whether its silence was said, and the writers whose QoS was.
    said_silent: bool,
    said: std::collections::BTreeSet<String>,
}

/// A writer's QoS as DDS discovery announced it, in ROS 2's words.
struct Offered {
    guid: String,
    reliable: bool,
    /// Volatile, or at least transient-local.
    transient_local: bool,
}

/// Says once on stderr, for each subscription, what keeps its messages away,
/// since DDS itself says nothing: a publisher whose QoS it cannot match (a
/// `reliable` reader and a best-effort writer, a `transient_local` request
/// and a volatile writer), naming both sides' policies; or no publisher it
/// can match after [`SILENCE`]. Runs on a thread of its own for the node's
/// life, from what discovery knows of the participant's remote writers.
fn watch_publishers(
    participant: ros2_client::dds::rustdds::DomainParticipant,
    watched: Arc<Mutex<Vec<Watched>>>,
    domain: u16,
) {
    use ros2_client::dds::rustdds::policy;
    loop {
        std::thread::sleep(Duration::from_millis(500));
        let writers = participant.discovered_writers();
        let mut watched = watched.lock().unwrap_or_else(|e| e.into_inner());
        for w in watched.iter_mut() {
            let offered: Vec<Offered> = writers
                .iter()
                .filter(|d| d.publication_topic_data.topic_name == w.dds_topic)
                .map(|d| {
                    let t = &d.publication_topic_data;
                    Offered {
                        guid: format!("{:?}", t.key),
                        // DDS's defaults where the writer announced none.
                        reliable: !matches!(t.reliability, Some(policy::Reliability::BestEffort)),
                        transient_local: !matches!(
                            t.durability,
                            None | Some(policy::Durability::Volatile)
                        ),
                    }
                })
                .collect();
            let wants_reliable = w.reliability == Reliability::Reliable;
            let mut matched = 0;
            for o in &offered {
                if wants_reliable && !o.reliable {
                    if w.said.insert(o.guid.clone()) {
                        eprintln!(
                            "warning: {}: a publisher offers QoS this subscription cannot match (offered: reliability best_effort, durability {}; requested: reliability reliable, durability volatile): nothing it publishes reaches hoi; set ros2.reliability = \"best_effort\" (--reliability best-effort), which matches best-effort and reliable publishers alike",
                            w.topic,
                            if o.transient_local {
                                "transient_local"
                            } else {
                                "volatile"
                            }
                        );
                    }
                } else {
                    matched += 1;
                }
            }
            if matched == 0 && !w.said_silent && w.since.elapsed() >= SILENCE {
                w.said_silent = true;
                eprintln!(
                    "warning: {}: no publisher this subscription can match after {} s (requested: reliability {}, durability volatile, DDS domain {domain}; {} publisher{} seen on the topic): check the topic name, ROS_DOMAIN_ID and the discovery range (ROS_AUTOMATIC_DISCOVERY_RANGE)",
                    w.topic,
                    SILENCE.as_secs(),
                    if wants_reliable {
                        "reliable"
                    } else {
                        "best_effort"
                    },
                    offered.len(),
                    if offered.len() == 1 { "" } else { "s" }
                );
            }
        }
    }
}

impl RosNode {
    /// Starts the node of `config` with `args`'s discovery range and, over
    /// the config, its `--ros-args`.
    pub fn start(config: Ros2Config, args: &NodeArgs) -> Result<Self> {
        let localhost_only = args.localhost_only()?;
        let config = args.ros_args.over(&config)?;
        let domain = domain(&config)?;
        let mut participant = DomainParticipantBuilder::new(domain);
        if localhost_only {
            participant = participant
                .with_only_networks([std::net::IpAddr::from([127, 0, 0, 1])])
                .same_host_loopback(true);
        }
        let participant = participant
            .build()
            .with_context(|| format!("cannot join DDS domain {domain}"))?;
        let watched = Arc::new(Mutex::new(Vec::new()));
        {
            let (participant, watched) = (participant.clone(), Arc::clone(&watched));
            std::thread::spawn(move || watch_publishers(participant, watched, domain));
        }
        let context = Context::from_domain_participant(participant)
            .context("cannot start the ROS 2 context")?;
        let name = NodeName::new(&config.namespace, &config.node)
            .map_err(|e| anyhow::anyhow!("node name {:?}: {e:?}", config.node))?;
        let mut node = context
            .new_node(name, NodeOptions::new().enable_rosout(false))
            .map_err(|e| anyhow::anyhow!("cannot create the ROS 2 node: {e:?}"))?;
        let spinner = node
            .spinner()
            .map_err(|e| anyhow::anyhow!("cannot spin the ROS 2 node: {e:?}"))?;
        std::thread::spawn(move || futures::executor::block_on(spinner.spin()));
        Ok(Self {
            node,
            config,
            watched,
        })
    }

    /// Keep-last `depth`, volatile, with `reliability`; a reliable writer
    /// waits up to 100 ms for a full reader queue.
    fn qos(&self, reliability: Reliability) -> QosProfile {
        let q = QosProfile::subscription_default().history(History::KeepLast {
            depth: self.config.depth,
        });
        match reliability {
            Reliability::Reliable => q.reliability(qos::Reliability::Reliable {
                when_full: WhenFull::DEFAULT,
            }),
            Reliability::BestEffort => q.reliability(qos::Reliability::BestEffort),
        }
    }

    fn topic(&mut self, topic: &str, ros_type: &str, qos: &QosProfile) -> Result<Topic> {
        let name =
            Name::parse(topic).map_err(|e| anyhow::anyhow!("topic name {topic:?}: {e:?}"))?;
        let (package, kind) = type_name(ros_type);
        self.node
            .create_topic(&name, MessageTypeName::new(package, kind), qos)
            .with_context(|| format!("cannot create the topic {topic}"))
    }

    /// A subscription with the configured reliability (`best_effort` by
    /// default, which matches best-effort and reliable publishers: most
    /// perception drivers publish with ROS 2's sensor-data QoS), watched by
    /// [`watch_publishers`].
    pub fn subscribe<M: 'static + DeserializeOwned>(
        &mut self,
        topic: &str,
        ros_type: &str,
    ) -> Result<Subscription<M>> {
        let reliability = self.config.reliability;
        let qos = self.qos(reliability);
        let t = self.topic(topic, ros_type, &qos)?;
        let subscription = self
            .node
            .create_subscription(&t, Some(qos))
            .with_context(|| format!("cannot subscribe to {topic}"))?;
        self.watched
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .push(Watched {
                topic: topic.to_string(),
                dds_topic: format!("rt{topic}"),
                reliability,
                since: std::time::Instant::now(),
                said_silent: false,
                said: Default::default(),
            });
        Ok(subscription)
    }

    pub fn publish_on<M: Serialize>(
        &mut self,
        topic: &str,
        ros_type: &str,
    ) -> Result<Publisher<M>> {
        // Answers are published reliable whatever the subscriptions take: a
        // reliable writer matches every reader, and its answers are not lost.
        let qos = self.qos(Reliability::Reliable);
        let t = self.topic(topic, ros_type, &qos)?;
        self.node
            .create_publisher(&t, Some(qos))
            .with_context(|| format!("cannot publish on {topic}"))
    }
}

/// `vision_msgs/msg/Detection3DArray` → (`vision_msgs`, `Detection3DArray`).
fn type_name(ros_type: &str) -> (&str, &str) {
    let package = ros_type.split('/').next().unwrap_or_default();
    (package, ros_type.rsplit('/').next().unwrap_or_default())
}

/// Set by SIGINT / SIGTERM: the loops finish the message in hand, print what
/// they counted and return, so a node stops cleanly (its peers are told).
pub fn stop_flag() -> Result<Arc<AtomicBool>> {
    let flag = Arc::new(AtomicBool::new(false));
    for signal in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(signal, Arc::clone(&flag))?;
    }
    Ok(flag)
}

pub fn stopped(flag: &AtomicBool) -> bool {
    flag.load(Ordering::Relaxed)
}

/// One message taken from one of two subscriptions, or an undecodable one.
pub enum Taken<A, B> {
    First(A),
    Second(B),
    BadFirst,
    BadSecond,
}

/// Everything two subscriptions hold now, in the order the publishers stamped
/// it (source timestamp, else when it was received), so that a label or a pose
/// and the detections after it pair up even when both arrive in one wake-up.
/// Undecodable messages, which carry no stamp, come first.
pub fn take_both<A, B>(
    first: &Subscription<A>,
    second: Option<&Subscription<B>>,
) -> Vec<Taken<A, B>>
where
    A: 'static + DeserializeOwned,
    B: 'static + DeserializeOwned,
{
    let mut taken: Vec<(i64, Taken<A, B>)> = Vec::new();
    drain(first, Taken::First, || Taken::BadFirst, &mut taken);
    if let Some(second) = second {
        drain(second, Taken::Second, || Taken::BadSecond, &mut taken);
    }
    // Stable: one publisher's messages keep their order on equal stamps.
    taken.sort_by_key(|(t, _)| *t);
    taken.into_iter().map(|(_, m)| m).collect()
}

/// Everything `subscription` holds, each with its stamp (see [`take_both`]).
fn drain<M, T>(
    subscription: &Subscription<M>,
    wrap: impl Fn(M) -> T,
    bad: impl Fn() -> T,
    into: &mut Vec<(i64, T)>,
) where
    M: 'static + DeserializeOwned,
{
    let stamp = |info: &ros2_client::MessageInfo| {
        info.source_timestamp()
            .or(info.received_timestamp())
            .map_or(i64::MAX, |t| t.to_nanos())
    };
    loop {
        match subscription.take() {
            Ok(None) => break,
            Ok(Some((m, info))) => into.push((stamp(&info), wrap(m))),
            Err(_) => into.push((i64::MIN, bad())),
        }
    }
}

/// Waits for the registered subscriptions to have data, or `timeout`.
pub fn wait(poll: &mut mio::Poll, events: &mut mio::Events, timeout: Duration) -> Result<()> {
    match poll.poll(events, Some(timeout)) {
        Err(e) if e.kind() != std::io::ErrorKind::Interrupted => Err(e.into()),
        _ => Ok(()),
    }
}

//! A ROS 2 node with no ROS installation, over either middleware ROS 2 nodes
//! run on. DDS: `ros2-client` on RustDDS (pure Rust), which speaks the RTPS
//! wire protocol and ROS 2's topic and type name mangling (`rt/<topic>`,
//! `vision_msgs::msg::dds_::Detection3DArray_`), so stock ROS 2 nodes with
//! Fast DDS or Cyclone DDS see it as one of their own. Zenoh: rmw_zenoh_cpp's
//! key expressions and liveliness tokens ([`super::rmw_zenoh`]), chosen by
//! `[ros2] rmw = "zenoh"` or `RMW_IMPLEMENTATION=rmw_zenoh_cpp`. The commands
//! see one [`RosNode`], its [`Subscription`]s and [`Publisher`]s, whichever
//! it is.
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
use ros2_client::{Context, MessageTypeName, Name, Node, NodeName, QosProfile};
use serde::Serialize;
use serde::de::DeserializeOwned;

use super::rmw_zenoh::{self, ZenohNode};
use super::{Reliability, Rmw, Ros2Config};

/// What a ROS 2 command sets over its `[ros2]` section (the node flags
/// `hoi ros2`, `hoi record` and `hoi robot --ros2` share); `None` keeps the
/// section's value.
#[derive(Debug, Clone, Default)]
pub struct NodeOptions {
    /// The node's name [config: ros2.node].
    pub node: Option<String>,
    /// vision_msgs/Detection3DArray topic [config: ros2.detections_topic].
    pub detections_topic: Option<String>,
    /// ROS 2 domain [config: ros2.domain_id; else ROS_DOMAIN_ID; else 0].
    pub domain_id: Option<u16>,
    /// Middleware: dds, or zenoh as rmw_zenoh_cpp speaks it [config:
    /// ros2.rmw; else RMW_IMPLEMENTATION; else dds].
    pub rmw: Option<Rmw>,
    /// QoS reliability of the subscriptions: best-effort matches every
    /// publisher, reliable only reliable ones; answers are published
    /// reliable [config: ros2.reliability, default best-effort].
    pub reliability: Option<Reliability>,
    /// QoS history depth [config: ros2.depth].
    pub depth: Option<usize>,
    /// Discover peers on this machine only, as
    /// ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST (or ROS_LOCALHOST_ONLY=1) does.
    pub localhost_only: bool,
    /// ROS 2's own arguments after `--ros-args` (see [`super::ros_args`]),
    /// taken off the command line before clap reads it.
    pub ros_args: super::ros_args::RosArgs,
}

impl NodeOptions {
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
        if self.rmw.is_some() {
            c.rmw = self.rmw;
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

/// A running node, over DDS or rmw_zenoh, with the config it runs.
pub struct RosNode {
    pub config: Ros2Config,
    transport: Transport,
}

enum Transport {
    /// The DDS node (spun on a thread of its own, so `ros2 node list` shows
    /// it), the poll its subscriptions wake, and the subscriptions
    /// [`watch_publishers`] looks after.
    Dds {
        node: Box<Node>,
        poll: mio::Poll,
        events: mio::Events,
        watched: Arc<Mutex<Vec<Watched>>>,
    },
    Zenoh(ZenohNode),
}

/// A subscription of either middleware.
pub struct Subscription<M> {
    inner: Inner<M>,
}

enum Inner<M> {
    Dds(Box<ros2_client::Subscription<M>>),
    /// Raw CDR, decoded as it is taken.
    Zenoh(rmw_zenoh::Reader, std::marker::PhantomData<fn() -> M>),
}

/// A publisher of either middleware.
pub struct Publisher<M: Serialize> {
    inner: Outer<M>,
}

enum Outer<M: Serialize> {
    Dds(ros2_client::Publisher<M>),
    Zenoh(rmw_zenoh::Writer, std::marker::PhantomData<fn(M)>),
}

impl<M: 'static + DeserializeOwned> Subscription<M> {
    /// The next message and its stamp (the publisher's source timestamp,
    /// else when it arrived, in ns), an `Err` naming why one did not decode,
    /// or `None` when there is none.
    pub fn take(&self) -> Option<std::result::Result<(M, i64), String>> {
        match &self.inner {
            Inner::Dds(s) => {
                let stamp = |info: &ros2_client::MessageInfo| {
                    info.source_timestamp()
                        .or(info.received_timestamp())
                        .map_or(i64::MAX, |t| t.to_nanos())
                };
                match s.take() {
                    Ok(None) => None,
                    Ok(Some((m, info))) => Some(Ok((m, stamp(&info)))),
                    Err(e) => Some(Err(format!("{e:?}"))),
                }
            }
            Inner::Zenoh(r, _) => {
                let (bytes, stamp) = r.take()?;
                Some(
                    super::msgs::from_cdr::<M>(&bytes)
                        .map(|m| (m, stamp))
                        .map_err(|e| format!("{e:#}")),
                )
            }
        }
    }
}

impl<M: Serialize> Publisher<M> {
    pub fn publish(&self, message: M) -> Result<()> {
        match &self.inner {
            Outer::Dds(p) => p
                .publish(message)
                .map_err(|e| anyhow::anyhow!("DDS write: {e}")),
            Outer::Zenoh(w, _) => w.publish(super::msgs::to_cdr(&message)?),
        }
    }
}

/// How long a subscription may go without a publisher it can match before
/// it is said (a driver started a moment later is no news).
pub(crate) const SILENCE: Duration = Duration::from_secs(3);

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
    /// the config, its `--ros-args`, on the middleware the config or
    /// `RMW_IMPLEMENTATION` picks.
    pub fn start(config: Ros2Config, args: &NodeOptions) -> Result<Self> {
        let config = args.ros_args.over(&config)?;
        let domain = domain(&config)?;
        if Rmw::chosen(config.rmw)? == Rmw::Zenoh {
            // The discovery range is the router's business (rmw_zenoh's
            // session listens on localhost and finds peers through it).
            let node = ZenohNode::start(domain, &config.namespace, &config.node)?;
            return Ok(Self {
                config,
                transport: Transport::Zenoh(node),
            });
        }
        let localhost_only = args.localhost_only()?;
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
            .new_node(name, ros2_client::NodeOptions::new().enable_rosout(false))
            .map_err(|e| anyhow::anyhow!("cannot create the ROS 2 node: {e:?}"))?;
        let spinner = node
            .spinner()
            .map_err(|e| anyhow::anyhow!("cannot spin the ROS 2 node: {e:?}"))?;
        std::thread::spawn(move || futures::executor::block_on(spinner.spin()));
        Ok(Self {
            config,
            transport: Transport::Dds {
                node: Box::new(node),
                poll: mio::Poll::new()?,
                events: mio::Events::with_capacity(8),
                watched,
            },
        })
    }

    /// Where the node is, for its start line: `DDS domain 3`, or
    /// `rmw_zenoh, domain 0, router ["tcp/localhost:7447"]`.
    pub fn describe(&self) -> String {
        match &self.transport {
            Transport::Dds { node, .. } => format!("DDS domain {}", node.domain_id()),
            Transport::Zenoh(z) => z.describe(),
        }
    }

    /// Waits for a message on any of the node's subscriptions, or `timeout`.
    pub fn wait(&mut self, timeout: Duration) -> Result<()> {
        match &mut self.transport {
            Transport::Dds { poll, events, .. } => match poll.poll(events, Some(timeout)) {
                Err(e) if e.kind() != std::io::ErrorKind::Interrupted => Err(e.into()),
                _ => Ok(()),
            },
            Transport::Zenoh(z) => {
                z.wait(timeout);
                Ok(())
            }
        }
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

    /// A subscription with the configured reliability (`best_effort` by
    /// default, which matches best-effort and reliable publishers: most
    /// perception drivers publish with ROS 2's sensor-data QoS), watched so
    /// that a publisher it cannot hear is said.
    pub fn subscribe<M: 'static + DeserializeOwned>(
        &mut self,
        topic: &str,
        ros_type: &str,
    ) -> Result<Subscription<M>> {
        let reliability = self.config.reliability;
        let qos = self.qos(reliability);
        let depth = self.config.depth;
        let inner = match &mut self.transport {
            Transport::Zenoh(z) => Inner::Zenoh(
                z.subscribe(topic, ros_type, reliability, depth)?,
                std::marker::PhantomData,
            ),
            Transport::Dds {
                node,
                poll,
                watched,
                ..
            } => {
                let t = dds_topic(node, topic, ros_type, &qos)?;
                let mut subscription = node
                    .create_subscription(&t, Some(qos))
                    .with_context(|| format!("cannot subscribe to {topic}"))?;
                let mut watched = watched.lock().unwrap_or_else(|e| e.into_inner());
                poll.registry().register(
                    &mut subscription,
                    mio::Token(watched.len()),
                    mio::Interest::READABLE,
                )?;
                watched.push(Watched {
                    topic: topic.to_string(),
                    dds_topic: format!("rt{topic}"),
                    reliability,
                    since: std::time::Instant::now(),
                    said_silent: false,
                    said: Default::default(),
                });
                Inner::Dds(Box::new(subscription))
            }
        };
        Ok(Subscription { inner })
    }

    pub fn publish_on<M: Serialize>(
        &mut self,
        topic: &str,
        ros_type: &str,
    ) -> Result<Publisher<M>> {
        // Answers are published reliable whatever the subscriptions take: a
        // reliable writer matches every reader, and its answers are not lost.
        let qos = self.qos(Reliability::Reliable);
        let depth = self.config.depth;
        let inner = match &mut self.transport {
            Transport::Zenoh(z) => Outer::Zenoh(
                z.publish_on(topic, ros_type, depth)?,
                std::marker::PhantomData,
            ),
            Transport::Dds { node, .. } => {
                let t = dds_topic(node, topic, ros_type, &qos)?;
                Outer::Dds(
                    node.create_publisher(&t, Some(qos))
                        .with_context(|| format!("cannot publish on {topic}"))?,
                )
            }
        };
        Ok(Publisher { inner })
    }
}

fn dds_topic(node: &mut Node, topic: &str, ros_type: &str, qos: &QosProfile) -> Result<Topic> {
    let name = Name::parse(topic).map_err(|e| anyhow::anyhow!("topic name {topic:?}: {e:?}"))?;
    let (package, kind) = type_name(ros_type);
    node.create_topic(&name, MessageTypeName::new(package, kind), qos)
        .with_context(|| format!("cannot create the topic {topic}"))
}

/// `vision_msgs/msg/Detection3DArray` → (`vision_msgs`, `Detection3DArray`).
fn type_name(ros_type: &str) -> (&str, &str) {
    let package = ros_type.split('/').next().unwrap_or_default();
    (package, ros_type.rsplit('/').next().unwrap_or_default())
}

/// How often [`Diagnostics`] publishes.
const DIAGNOSTICS_PERIOD: Duration = Duration::from_secs(2);

/// A command's counts on `/diagnostics` (`diagnostic_msgs/DiagnosticArray`,
/// where `rqt_runtime_monitor` and the diagnostic aggregator look), every
/// [`DIAGNOSTICS_PERIOD`] and once more at the end, so that a robot's
/// operator sees skipped messages while the node runs, not only at its
/// exit. The level is WARN once anything was skipped.
pub struct Diagnostics {
    publisher: Publisher<super::msgs::DiagnosticArray>,
    name: String,
    node: String,
    last: Option<std::time::Instant>,
}

impl Diagnostics {
    /// Publishes `counts` (then `skipped`, each why with its count) if the
    /// period has passed since the last time, or `now`.
    pub fn tick(&mut self, counts: &[(&str, u64)], skipped: &super::mapping::Skipped, now: bool) {
        if !now && self.last.is_some_and(|t| t.elapsed() < DIAGNOSTICS_PERIOD) {
            return;
        }
        self.last = Some(std::time::Instant::now());
        use super::msgs::{DiagnosticArray, DiagnosticStatus, Header, KeyValue, Time};
        let total: usize = skipped.values().sum();
        let mut values: Vec<KeyValue> = counts
            .iter()
            .map(|(k, v)| KeyValue {
                key: k.to_string(),
                value: v.to_string(),
            })
            .collect();
        values.extend(skipped.iter().map(|(why, n)| KeyValue {
            key: format!("skipped: {why}"),
            value: n.to_string(),
        }));
        let mut message: Vec<String> = counts.iter().map(|(k, v)| format!("{v} {k}")).collect();
        message.push(format!("{total} skipped"));
        let status = DiagnosticStatus {
            level: u8::from(total > 0),
            name: self.name.clone(),
            message: message.join(", "),
            hardware_id: self.node.clone(),
            values,
        };
        // Diagnostics are for people watching; a failed one is not worth
        // stopping the node for, and the next comes in two seconds.
        let _ = self.publisher.publish(DiagnosticArray {
            header: Header {
                stamp: Time::now(),
                frame_id: String::new(),
            },
            status: vec![status],
        });
    }
}

impl RosNode {
    /// The node's `/diagnostics`, under `name` (`hoi ros2: /hoi`).
    pub fn diagnostics(&mut self, command: &str) -> Result<Diagnostics> {
        let publisher = self.publish_on("/diagnostics", super::msgs::DIAGNOSTIC_ARRAY)?;
        let node = self.config.qualified_node();
        Ok(Diagnostics {
            publisher,
            name: format!("{command}: {node}"),
            node,
            last: None,
        })
    }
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
    while let Some(m) = subscription.take() {
        match m {
            Ok((m, stamp)) => into.push((stamp, wrap(m))),
            Err(_) => into.push((i64::MIN, bad())),
        }
    }
}

//! ROS 2 over Zenoh as rmw_zenoh_cpp speaks it, on the zenoh crate hoi
//! already builds for its fleet (no new dependency):
//!
//! - a message on topic `/a/b` of type `pkg/msg/T` is a Zenoh `put` on
//!   `<domain>/a/b/pkg::msg::dds_::T_/<RIHS01 hash>`, its payload the CDR
//!   bytes a DDS node would send (encapsulation header first), with an
//!   attachment of the publisher's sequence number, the source timestamp
//!   (ns since the epoch) and its 16-byte GID;
//! - a node, each publisher and each subscription hold a liveliness token
//!   under `@ros2_lv/<domain>/<session id>/<node>/<entity>/<NN|MP|MS>/…`
//!   naming the namespace, node, topic, type, hash and QoS, which is how
//!   `ros2 node list` and `ros2 topic list` on an rmw_zenoh machine see hoi;
//! - the session is a Zenoh peer that reaches the others through the Zenoh
//!   router (`rmw_zenohd`) at `tcp/localhost:7447`, with multicast scouting
//!   off, as rmw_zenoh's default session configuration has it.
//!   `ZENOH_SESSION_CONFIG_URI` (a JSON5 file, read key by key over these
//!   defaults) and `ZENOH_CONFIG_OVERRIDE` (`key=value;key=value`, JSON5
//!   values) change it as they change rmw_zenoh's.
//!
//! Why not ros2-client's own `zenoh` feature: it publishes a placeholder hash
//! for every type outside a built-in table (vision_msgs among them), so a
//! stock rmw_zenoh subscriber would never match hoi's answers; the hashes
//! here are computed from the definitions ([`super::type_hash`]). The
//! `hiroz` crates would bring a second ROS 2 stack with its own message
//! generation for the four types hoi speaks.
//!
//! Subscriptions match any hash (`*` in its place), so that a publisher
//! built from another release of a package is still heard; the watcher says
//! so, since a stock rmw_zenoh node would not hear it.

use std::collections::{BTreeMap, BTreeSet, VecDeque};
use std::sync::atomic::{AtomicI64, AtomicU32, Ordering};
use std::sync::{Arc, Condvar, Mutex};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use anyhow::{Result, anyhow, bail};
use sha2::{Digest, Sha256};
use zenoh::Wait;

use super::Reliability;
use super::node::SILENCE;
use super::type_hash::{dds_type_name, rihs01};

/// Where rmw_zenoh's nodes find their router unless configured otherwise.
pub const DEFAULT_ROUTER: &str = "tcp/localhost:7447";

/// The largest Zenoh message hoi takes in: 4 MiB holds a Detection3DArray
/// of several thousand detections. Zenoh's own default is 1 GiB, reassembled
/// in memory before hoi could refuse it.
pub const MAX_MESSAGE: usize = 4 << 20;

/// Wakes the node's loop when any subscription has a message.
#[derive(Default)]
struct Wake {
    ready: Mutex<bool>,
    cv: Condvar,
}

impl Wake {
    fn notify(&self) {
        *self.ready.lock().unwrap_or_else(|e| e.into_inner()) = true;
        self.cv.notify_all();
    }

    fn wait(&self, timeout: Duration) {
        let ready = self.ready.lock().unwrap_or_else(|e| e.into_inner());
        let (mut ready, _) = self
            .cv
            .wait_timeout_while(ready, timeout, |r| !*r)
            .unwrap_or_else(|e| e.into_inner());
        *ready = false;
    }
}

/// A publisher another node announced with its liveliness token.
#[derive(Debug, Clone, PartialEq, Eq, PartialOrd, Ord)]
struct Announced {
    topic: String,
    dds_type: String,
    hash: String,
    node: String,
}

/// A subscription as the watcher sees it.
struct Watched {
    topic: String,
    dds_type: String,
    hash: String,
    since: Instant,
    said_silent: bool,
    said: BTreeSet<String>,
}

/// A node on an rmw_zenoh graph: its session, its liveliness token and what
/// it has heard of the other nodes' publishers.
pub struct ZenohNode {
    session: zenoh::Session,
    domain: u16,
    zid: String,
    /// `%`-mangled, as the tokens carry them.
    namespace: String,
    name: String,
    next_entity: AtomicU32,
    wake: Arc<Wake>,
    watched: Arc<Mutex<Vec<Watched>>>,
    connect: String,
    _node_token: zenoh::liveliness::LivelinessToken,
    _graph: zenoh::pubsub::Subscriber<()>,
}

/// Messages a subscription holds, oldest first, at most its depth.
struct Queue {
    messages: VecDeque<(Vec<u8>, i64)>,
    depth: usize,
}

/// A subscription: what arrived and has not been taken.
pub struct Reader {
    queue: Arc<Mutex<Queue>>,
    _subscriber: zenoh::pubsub::Subscriber<()>,
    _token: zenoh::liveliness::LivelinessToken,
}

/// A publisher: its key, GID and sequence number.
pub struct Writer {
    publisher: zenoh::pubsub::Publisher<'static>,
    gid: [u8; 16],
    sequence: AtomicI64,
    _token: zenoh::liveliness::LivelinessToken,
}

fn now_nanos() -> i64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as i64)
}

/// `/robot1/detections` → `%robot1%detections`: a name as one chunk of a
/// liveliness key, and `/` (the root namespace) the empty `%`.
fn mangle(name: &str) -> String {
    if name == "/" {
        "%".into()
    } else {
        name.replace('/', "%")
    }
}

/// rmw_zenoh's session settings, then `ZENOH_SESSION_CONFIG_URI` and
/// `ZENOH_CONFIG_OVERRIDE` over them.
fn session_config() -> Result<zenoh::Config> {
    use crate::zenoh_config::set;
    let mut c = zenoh::Config::default();
    set(&mut c, "mode", "\"peer\"")?;
    set(
        &mut c,
        "connect/endpoints",
        &format!("[\"{DEFAULT_ROUTER}\"]"),
    )?;
    set(&mut c, "listen/endpoints", "[\"tcp/localhost:0\"]")?;
    set(&mut c, "scouting/multicast/enabled", "false")?;
    set(
        &mut c,
        "transport/link/rx/max_message_size",
        &MAX_MESSAGE.to_string(),
    )?;
    if let Ok(uri) = std::env::var("ZENOH_SESSION_CONFIG_URI")
        && !uri.trim().is_empty()
    {
        crate::zenoh_config::overlay_file(&mut c, std::path::Path::new(uri.trim()))
            .map_err(|e| anyhow!("ZENOH_SESSION_CONFIG_URI: {e:#}"))?;
    }
    if let Ok(overrides) = std::env::var("ZENOH_CONFIG_OVERRIDE") {
        for part in overrides.split(';').filter(|p| !p.trim().is_empty()) {
            let Some((key, value)) = part.split_once('=') else {
                bail!(
                    "ZENOH_CONFIG_OVERRIDE: {part:?} is not key=value (for example connect/endpoints=[\"tcp/192.168.1.2:7447\"])"
                );
            };
            set(&mut c, key.trim(), value.trim())
                .map_err(|e| anyhow!("ZENOH_CONFIG_OVERRIDE: {e:#}"))?;
        }
    }
    Ok(c)
}

/// The source timestamp of an attachment (`None` when it has none hoi can
/// read). rmw_zenoh writes the sequence number and timestamp as 8-byte
/// little-endian integers and then the GID with its length (16); its first
/// Jazzy releases put each field's name, a string, before it.
fn source_timestamp(attachment: &[u8]) -> Option<i64> {
    let int = |b: &[u8]| Some(i64::from_le_bytes(b.get(..8)?.try_into().ok()?));
    const NAMED: &[u8] = b"\x0fsequence_number";
    if let Some(rest) = attachment.strip_prefix(NAMED) {
        // name, seq, name ("source_timestamp", 16 bytes and its length), ts
        let rest = rest.get(8..)?;
        return int(rest.strip_prefix(b"\x10source_timestamp")?);
    }
    if attachment.len() < 8 + 8 + 16 {
        return None;
    }
    int(&attachment[8..])
}

impl ZenohNode {
    /// Joins domain `domain` as `namespace`/`name`, and starts the thread
    /// that says what keeps a subscription's messages away.
    pub fn start(domain: u16, namespace: &str, name: &str) -> Result<Self> {
        let config = session_config()?;
        let connect = config
            .get_json("connect/endpoints")
            .unwrap_or_else(|_| "?".into());
        let described = crate::zenoh_config::describe(&config);
        crate::zenoh_config::log_from_env();
        let session = zenoh::open(config)
            .wait()
            .map_err(|e| anyhow!("cannot open a zenoh session ({described}): {e}"))?;
        let zid = session.zid().to_string();
        let namespace = mangle(namespace);
        let node_token = session
            .liveliness()
            .declare_token(format!(
                "@ros2_lv/{domain}/{zid}/0/0/NN/%/{namespace}/{name}"
            ))
            .wait()
            .map_err(|e| anyhow!("cannot declare the node's liveliness token: {e}"))?;
        let announced: Arc<Mutex<BTreeMap<String, Announced>>> = Arc::default();
        let graph = {
            let announced = Arc::clone(&announced);
            session
                .liveliness()
                .declare_subscriber(format!("@ros2_lv/{domain}/**"))
                .history(true)
                .callback(move |sample| {
                    let key = sample.key_expr().as_str().to_string();
                    let mut a = announced.lock().unwrap_or_else(|e| e.into_inner());
                    match sample.kind() {
                        zenoh::sample::SampleKind::Put => {
                            if let Some(p) = publisher_of(&key) {
                                a.insert(key, p);
                            }
                        }
                        zenoh::sample::SampleKind::Delete => {
                            a.remove(&key);
                        }
                    }
                })
                .wait()
                .map_err(|e| anyhow!("cannot watch the ROS 2 graph: {e}"))?
        };
        let watched: Arc<Mutex<Vec<Watched>>> = Arc::default();
        {
            let (watched, session, connect) =
                (Arc::clone(&watched), session.clone(), connect.clone());
            std::thread::spawn(move || watch(session, announced, watched, domain, connect));
        }
        Ok(Self {
            session,
            domain,
            zid,
            namespace,
            name: name.to_string(),
            next_entity: AtomicU32::new(1),
            wake: Arc::default(),
            watched,
            connect,
            _node_token: node_token,
            _graph: graph,
        })
    }

    /// `rmw_zenoh, domain 0, router ["tcp/localhost:7447"]`.
    pub fn describe(&self) -> String {
        format!("rmw_zenoh, domain {}, router {}", self.domain, self.connect)
    }

    /// `@ros2_lv/…` of a new publisher (`MP`) or subscription (`MS`).
    fn token_key(&self, kind: &str, topic: &str, ros_type: &str, qos: &str) -> Result<String> {
        let hash = rihs01(ros_type).ok_or_else(|| anyhow!("no definition of {ros_type}"))?;
        let id = self.next_entity.fetch_add(1, Ordering::Relaxed);
        Ok(format!(
            "@ros2_lv/{}/{}/0/{id}/{kind}/%/{}/{}/{}/{}/{hash}/{qos}",
            self.domain,
            self.zid,
            self.namespace,
            self.name,
            mangle(topic),
            dds_type_name(ros_type),
        ))
    }

    /// rmw_zenoh's QoS chunk: reliability (empty: reliable, 2: best effort),
    /// durability (empty: volatile), keep-last depth, and default deadline,
    /// lifespan and liveliness.
    fn qos(reliability: Reliability, depth: usize) -> String {
        let r = match reliability {
            Reliability::Reliable => "",
            Reliability::BestEffort => "2",
        };
        format!("{r}::,{depth}:,:,:,,")
    }

    /// A subscription to `topic` keeping the latest `depth` messages.
    pub fn subscribe(
        &self,
        topic: &str,
        ros_type: &str,
        reliability: Reliability,
        depth: usize,
    ) -> Result<Reader> {
        let dds_type = dds_type_name(ros_type);
        let hash = rihs01(ros_type).ok_or_else(|| anyhow!("no definition of {ros_type}"))?;
        let key = format!(
            "{}/{}/{dds_type}/*",
            self.domain,
            topic.trim_start_matches('/')
        );
        let queue = Arc::new(Mutex::new(Queue {
            messages: VecDeque::new(),
            depth,
        }));
        let subscriber = {
            let (queue, wake) = (Arc::clone(&queue), Arc::clone(&self.wake));
            self.session
                .declare_subscriber(key)
                .callback(move |sample| {
                    let stamp = sample
                        .attachment()
                        .and_then(|a| source_timestamp(&a.to_bytes()))
                        .unwrap_or_else(now_nanos);
                    let payload = sample.payload().to_bytes().into_owned();
                    let mut q = queue.lock().unwrap_or_else(|e| e.into_inner());
                    // Keep-last, as the DDS reader's history: the oldest go.
                    while q.messages.len() >= q.depth {
                        q.messages.pop_front();
                    }
                    q.messages.push_back((payload, stamp));
                    drop(q);
                    wake.notify();
                })
                .wait()
                .map_err(|e| anyhow!("cannot subscribe to {topic}: {e}"))?
        };
        let token = self.declare(&self.token_key(
            "MS",
            topic,
            ros_type,
            &Self::qos(reliability, depth),
        )?)?;
        self.watched
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .push(Watched {
                topic: topic.to_string(),
                dds_type,
                hash,
                since: Instant::now(),
                said_silent: false,
                said: BTreeSet::new(),
            });
        Ok(Reader {
            queue,
            _subscriber: subscriber,
            _token: token,
        })
    }

    /// A reliable publisher on `topic`.
    pub fn publish_on(&self, topic: &str, ros_type: &str, depth: usize) -> Result<Writer> {
        let hash = rihs01(ros_type).ok_or_else(|| anyhow!("no definition of {ros_type}"))?;
        let key = format!(
            "{}/{}/{}/{hash}",
            self.domain,
            topic.trim_start_matches('/'),
            dds_type_name(ros_type)
        );
        let publisher = self
            .session
            .declare_publisher(key)
            .wait()
            .map_err(|e| anyhow!("cannot publish on {topic}: {e}"))?;
        let token_key = self.token_key(
            "MP",
            topic,
            ros_type,
            &Self::qos(Reliability::Reliable, depth),
        )?;
        // Any 16 bytes that name this publisher and no other do: the GID is
        // opaque to subscribers.
        let mut gid = [0u8; 16];
        gid.copy_from_slice(&Sha256::digest(token_key.as_bytes())[..16]);
        Ok(Writer {
            publisher,
            gid,
            sequence: AtomicI64::new(0),
            _token: self.declare(&token_key)?,
        })
    }

    fn declare(&self, key: &str) -> Result<zenoh::liveliness::LivelinessToken> {
        self.session
            .liveliness()
            .declare_token(key.to_string())
            .wait()
            .map_err(|e| anyhow!("cannot declare the liveliness token {key}: {e}"))
    }

    /// Waits for a message on any subscription, or `timeout`.
    pub fn wait(&self, timeout: Duration) {
        self.wake.wait(timeout);
    }
}

impl Reader {
    /// The oldest message not yet taken, with its source timestamp.
    pub fn take(&self) -> Option<(Vec<u8>, i64)> {
        self.queue
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .messages
            .pop_front()
    }
}

impl Writer {
    /// Sends CDR `payload` with the attachment rmw_zenoh's subscribers read.
    pub fn publish(&self, payload: Vec<u8>) -> Result<()> {
        let sequence = self.sequence.fetch_add(1, Ordering::Relaxed) + 1;
        let mut attachment = Vec::with_capacity(33);
        attachment.extend(sequence.to_le_bytes());
        attachment.extend(now_nanos().to_le_bytes());
        attachment.push(16);
        attachment.extend(self.gid);
        self.publisher
            .put(payload)
            .attachment(attachment)
            .wait()
            .map_err(|e| anyhow!("zenoh put: {e}"))
    }
}

/// The publisher a liveliness key announces, if it is one.
fn publisher_of(key: &str) -> Option<Announced> {
    let chunks: Vec<&str> = key.split('/').collect();
    if chunks.len() < 12 || chunks[5] != "MP" {
        return None;
    }
    Some(Announced {
        topic: chunks[9].replace('%', "/"),
        dds_type: chunks[10].to_string(),
        hash: chunks[11].to_string(),
        node: format!("{}/{}", chunks[7].replace('%', "/"), chunks[8])
            .replace("//", "/")
            .to_string(),
    })
}

/// Says once on stderr what keeps a subscription's messages away: a
/// publisher of another type on its topic, one whose type hash differs (a
/// stock rmw_zenoh node would not hear it; hoi reads it), no publisher
/// after [`SILENCE`], or no router at all.
fn watch(
    session: zenoh::Session,
    announced: Arc<Mutex<BTreeMap<String, Announced>>>,
    watched: Arc<Mutex<Vec<Watched>>>,
    domain: u16,
    connect: String,
) {
    let started = Instant::now();
    let mut said_no_router = false;
    loop {
        std::thread::sleep(Duration::from_millis(500));
        if session.is_closed() {
            return;
        }
        let routers = session.info().routers_zid().wait().count();
        if routers == 0 && !said_no_router && started.elapsed() >= SILENCE {
            said_no_router = true;
            eprintln!(
                "warning: no Zenoh router reached at {connect} after {} s: rmw_zenoh nodes find each other through one; start it (ros2 run rmw_zenoh_cpp rmw_zenohd) or point ZENOH_CONFIG_OVERRIDE='connect/endpoints=[\"tcp/HOST:7447\"]' at yours",
                SILENCE.as_secs()
            );
        }
        let announced: Vec<Announced> = announced
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .values()
            .cloned()
            .collect();
        let mut watched = watched.lock().unwrap_or_else(|e| e.into_inner());
        for w in watched.iter_mut() {
            let on_topic: Vec<&Announced> =
                announced.iter().filter(|a| a.topic == w.topic).collect();
            for a in &on_topic {
                if a.dds_type != w.dds_type {
                    if w.said.insert(format!("type {}", a.dds_type)) {
                        eprintln!(
                            "warning: {}: {} publishes {} on it; hoi reads {}: nothing it publishes reaches hoi",
                            w.topic, a.node, a.dds_type, w.dds_type
                        );
                    }
                } else if a.hash != w.hash && w.said.insert(a.hash.clone()) {
                    eprintln!(
                        "warning: {}: {} publishes {} with type hash {}, hoi's definition hashes {} (another release of the package): hoi reads it and counts what does not decode, but stock rmw_zenoh nodes would not hear it",
                        w.topic, a.node, a.dds_type, a.hash, w.hash
                    );
                }
            }
            let matched = on_topic.iter().any(|a| a.dds_type == w.dds_type);
            if !matched && !w.said_silent && w.since.elapsed() >= SILENCE {
                w.said_silent = true;
                eprintln!(
                    "warning: {}: no rmw_zenoh publisher of {} after {} s (domain {domain}, {} router{} reached): check the topic name, ROS_DOMAIN_ID and the router",
                    w.topic,
                    w.dds_type,
                    SILENCE.as_secs(),
                    routers,
                    if routers == 1 { "" } else { "s" }
                );
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_are_mangled_into_one_chunk() {
        assert_eq!(mangle("/"), "%");
        assert_eq!(mangle("/robot1"), "%robot1");
        assert_eq!(mangle("/camera/detections"), "%camera%detections");
    }

    #[test]
    fn both_attachment_layouts_give_the_source_timestamp() {
        let mut current = Vec::new();
        current.extend(7i64.to_le_bytes());
        current.extend(1_700_000_000_123i64.to_le_bytes());
        current.push(16);
        current.extend([9u8; 16]);
        assert_eq!(source_timestamp(&current), Some(1_700_000_000_123));
        let mut named = Vec::new();
        named.extend(b"\x0fsequence_number");
        named.extend(7i64.to_le_bytes());
        named.extend(b"\x10source_timestamp");
        named.extend(42i64.to_le_bytes());
        named.extend(b"\x0asource_gid\x10");
        named.extend([9u8; 16]);
        assert_eq!(source_timestamp(&named), Some(42));
        assert_eq!(source_timestamp(&[1, 2, 3]), None);
        assert_eq!(source_timestamp(b"\x0fsequence_number\x01"), None);
    }

    #[test]
    fn a_publisher_token_is_read_back() {
        let key = "@ros2_lv/0/aac3178e146ba6f1/0/3/MP/%/%robot1/cam/%detections/vision_msgs::msg::dds_::Detection3DArray_/RIHS01_ab/2::,10:,:,:,,";
        let p = publisher_of(key).unwrap();
        assert_eq!(p.topic, "/detections");
        assert_eq!(p.node, "/robot1/cam");
        assert_eq!(p.dds_type, "vision_msgs::msg::dds_::Detection3DArray_");
        assert_eq!(p.hash, "RIHS01_ab");
        assert!(publisher_of(&key.replace("/MP/", "/MS/")).is_none());
        assert_eq!(ZenohNode::qos(Reliability::BestEffort, 10), "2::,10:,:,:,,");
        assert_eq!(ZenohNode::qos(Reliability::Reliable, 7), "::,7:,:,:,,");
    }
}

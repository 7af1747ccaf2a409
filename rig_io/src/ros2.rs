//! ROS 2 source and sink (`ros2-client` 0.12 on RustDDS), for `evdp live --bus ros2[:ID]` and
//! `evdp rig emulate --bus ros2[:ID]`.
//!
//! - [`TwinNode`]: the twin's side. Subscribes `/evdp/rig/sample` (`evdp_msgs/msg/RigSample`),
//!   publishes `/evdp/twin/prediction`, `/evdp/twin/residual` and `/evdp/twin/diagnostics`.
//! - [`RigNode`]: the emulated rig's side. Publishes `/evdp/rig/sample` and listens for protocol
//!   commands on `/evdp/rig/command` (`std_msgs/msg/String`, see [`RigCommand`]).
//!
//! Both use QoS reliable, volatile, keep-last [`QOS_DEPTH`] (CONTRACT.md section 2). On the wire
//! the topics are `rt/<topic>` and the types `evdp_msgs::msg::dds_::<Type>_`, as every ROS 2 RMW
//! names them, so `ros2 topic echo` (with `evdp_msgs` built by colcon) and plain DDS peers such as
//! Cyclone DDS see them.
//!
//! # Domain id
//! `ros2-client` does not read `ROS_DOMAIN_ID`: [`domain_for_bus`] resolves it from the bus
//! spelling (`ros2:ID` wins), else the `ROS_DOMAIN_ID` value, else 0. Valid ids are
//! 0..=[`MAX_DOMAIN_ID`] (the RTPS port mapping overflows above 232).
//!
//! # Threads and teardown
//! Each node owns a small tokio runtime (one worker) running the node's spinner (without it,
//! discovery events are not processed and `wait_for_*` return at once) and the SIGINT/SIGTERM
//! watcher; RustDDS runs its own event-loop thread. The caller's thread does the work through
//! blocking methods. [`TwinNode::shutdown`] / [`RigNode::shutdown`] (also run by `Drop`) tear
//! down in order: stop the spinner and await it, drop readers and writers, then topics, the node,
//! the context (whose participant then tells its peers it is leaving), and the runtime.
//!
//! # Drops
//! DDS sequence numbers are tracked per remote writer: a gap (samples overwritten in the
//! keep-last reader cache because the twin fell behind, or lost) is counted in
//! [`TwinNode::samples_lost`]. Samples that do not decode are counted in
//! [`TwinNode::read_errors`] and skipped.

use std::collections::HashMap;
use std::net::Ipv4Addr;
use std::time::Duration;

use recordings::msgs::{topics, Diagnostics, Residual, RigSample, TwinPrediction};
use ros2_client::qos::{Durability, History, WhenFull};
use ros2_client::{
    Context, Gid, MessageInfo, MessageTypeName, Name, Node, NodeName, NodeOptions, Publisher,
    QosProfile, Subscription,
};

/// Largest DDS domain id (RTPS port mapping: 7400 + 250 * id + offsets must fit in 16 bits).
pub const MAX_DOMAIN_ID: u16 = 232;
/// History depth of every endpoint (keep-last).
pub const QOS_DEPTH: usize = 100;
/// The environment variable ROS 2 tools read for the domain id.
pub const ROS_DOMAIN_ID_VAR: &str = "ROS_DOMAIN_ID";
/// When set to `1`, the participants bind and announce on 127.0.0.1 only (tests, or a twin and
/// an emulator on the same machine that must not reach the network).
pub const LOOPBACK_ONLY_VAR: &str = "EVDP_DDS_LOOPBACK_ONLY";

/// Errors of the ROS 2 link.
#[derive(Debug, thiserror::Error)]
pub enum Ros2Error {
    #[error("--bus {bus}: domain id `{id}` is not an integer in 0..={MAX_DOMAIN_ID} (ROS 2 domain ids; 0..=101 are safe on Linux)")]
    BadBusDomain { bus: String, id: String },
    #[error("--bus {bus}: {ROS_DOMAIN_ID_VAR}=`{value}` is not an integer in 0..={MAX_DOMAIN_ID}; fix or unset it, or give the domain as --bus ros2:ID")]
    BadEnvDomain { bus: String, value: String },
    #[error("ROS 2 topic name `{name}`: {reason}")]
    BadName { name: String, reason: String },
    #[error("ROS 2 / DDS: cannot {what}: {reason}")]
    Create { what: String, reason: String },
    #[error("ROS 2 / DDS: publishing on {topic}: {reason}")]
    Publish { topic: String, reason: String },
    #[error("cannot start the ROS 2 runtime: {0}")]
    Runtime(#[source] std::io::Error),
}

/// The domain id of a bus spelling: `Ok(None)` when `bus` is not a ROS 2 bus; `ros2:ID` gives ID;
/// `ros2` gives `ros_domain_id_env` (the value of `ROS_DOMAIN_ID`, empty meaning unset) or 0.
pub fn domain_for_bus(
    bus: &str,
    ros_domain_id_env: Option<&str>,
) -> Result<Option<u16>, Ros2Error> {
    let parse = |s: &str| s.trim().parse::<u16>().ok().filter(|d| *d <= MAX_DOMAIN_ID);
    if bus == "ros2" {
        return match ros_domain_id_env.map(str::trim).filter(|v| !v.is_empty()) {
            None => Ok(Some(0)),
            Some(v) => parse(v).map(Some).ok_or_else(|| Ros2Error::BadEnvDomain {
                bus: bus.into(),
                value: v.into(),
            }),
        };
    }
    match bus.strip_prefix("ros2:") {
        Some(id) => match parse(id) {
            Some(d) if !id.is_empty() && id.bytes().all(|b| b.is_ascii_digit()) => Ok(Some(d)),
            _ => Err(Ros2Error::BadBusDomain {
                bus: bus.into(),
                id: id.into(),
            }),
        },
        None => Ok(None),
    }
}

/// [`domain_for_bus`] with the process environment's `ROS_DOMAIN_ID`.
pub fn domain_for_bus_env(bus: &str) -> Result<Option<u16>, Ros2Error> {
    let env = std::env::var(ROS_DOMAIN_ID_VAR).ok();
    domain_for_bus(bus, env.as_deref())
}

/// Topic names (CONTRACT.md section 2 defaults).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Topics {
    pub rig_sample: String,
    pub twin_prediction: String,
    pub twin_residual: String,
    pub twin_diagnostics: String,
    pub rig_command: String,
}

impl Default for Topics {
    fn default() -> Self {
        Topics {
            rig_sample: topics::RIG_SAMPLE.into(),
            twin_prediction: topics::TWIN_PREDICTION.into(),
            twin_residual: topics::TWIN_RESIDUAL.into(),
            twin_diagnostics: topics::TWIN_DIAGNOSTICS.into(),
            rig_command: topics::RIG_COMMAND.into(),
        }
    }
}

/// Options of a node.
#[derive(Debug, Clone)]
pub struct Ros2Options {
    pub domain_id: u16,
    /// Bind and announce on 127.0.0.1 only.
    pub loopback_only: bool,
    /// Node namespace, e.g. `/evdp`.
    pub namespace: String,
    pub topics: Topics,
    /// Keep-last depth of every endpoint.
    pub depth: usize,
}

impl Ros2Options {
    /// Defaults on `domain_id`; `loopback_only` from `EVDP_DDS_LOOPBACK_ONLY=1`.
    pub fn new(domain_id: u16) -> Self {
        Ros2Options {
            domain_id,
            loopback_only: std::env::var(LOOPBACK_ONLY_VAR).is_ok_and(|v| v == "1"),
            namespace: "/evdp".into(),
            topics: Topics::default(),
            depth: QOS_DEPTH,
        }
    }
}

/// QoS of every endpoint: reliable (a full send window waits up to 20 ms, then the sample is
/// counted as a publish error), volatile, keep-last `depth`.
pub fn qos(depth: usize) -> QosProfile {
    QosProfile::publisher_default()
        .reliability_reliable(WhenFull::Wait(Duration::from_millis(20)))
        .durability(Durability::Volatile)
        .history(History::KeepLast {
            depth: depth.max(1),
        })
}

pub use crate::clock::now_ns;

/// Publish `m` on `w`; a refusal, or no publisher (the node was shut down), is counted in
/// `errors` and returns `false`, so every publish helper of both nodes behaves the same.
fn publish_counted<M: serde::Serialize>(w: Option<&Publisher<M>>, m: M, errors: &mut u64) -> bool {
    let ok = w.is_some_and(|w| w.publish(m).is_ok());
    if !ok {
        *errors += 1;
    }
    ok
}

/// Set by SIGINT or SIGTERM (watched from the moment the node starts); the one stop-signal
/// mechanism of the crate, [`crate::signals::StopSignal`].
pub use crate::signals::StopSignal;

/// Runtime, context, node and spinner shared by both sides.
struct Base {
    rt: tokio::runtime::Runtime,
    context: Option<Context>,
    node: Option<Node>,
    spinner: Option<tokio::task::JoinHandle<()>>,
    stop: StopSignal,
}

fn create_err(what: impl Into<String>) -> impl FnOnce(ros2_client::CreateError) -> Ros2Error {
    let what = what.into();
    move |e| Ros2Error::Create {
        what,
        reason: e.to_string(),
    }
}

fn topic_name(name: &str) -> Result<Name, Ros2Error> {
    Name::parse(name).map_err(|e| Ros2Error::BadName {
        name: name.into(),
        reason: format!("{e:?}"),
    })
}

impl Base {
    fn start(opts: &Ros2Options, node_name: &str) -> Result<Base, Ros2Error> {
        let rt = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(1)
            .thread_name("evdp-ros2")
            .enable_all()
            .build()
            .map_err(Ros2Error::Runtime)?;
        // Signals first, so that a SIGINT during start-up already means "stop" and not "die".
        let stop = StopSignal::new();
        crate::signals::watch_on(&rt, &stop).map_err(Ros2Error::Runtime)?;
        let mut builder = ros2_client::dds::rustdds::DomainParticipantBuilder::new(opts.domain_id);
        if opts.loopback_only {
            builder = builder.with_only_networks([Ipv4Addr::LOCALHOST]);
        }
        let participant = builder.build().map_err(|e| Ros2Error::Create {
            what: format!("create a DDS participant on domain {}", opts.domain_id),
            reason: e.to_string(),
        })?;
        let context = Context::from_domain_participant(participant)
            .map_err(create_err("create the ROS 2 context"))?;
        let name = NodeName::new(&opts.namespace, node_name).map_err(|e| Ros2Error::BadName {
            name: format!("{}/{node_name}", opts.namespace),
            reason: format!("{e:?}"),
        })?;
        let mut node = context
            .new_node(name, NodeOptions::new().enable_rosout(false))
            .map_err(|e| Ros2Error::Create {
                what: "create the ROS 2 node".into(),
                reason: format!("{e:?}"),
            })?;
        let spinner = node
            .spinner()
            .map_err(create_err("create the node's spinner"))?;
        let handle = rt.spawn(async move {
            // errors end the spinner; the node still publishes and receives without it
            let _ = spinner.spin().await;
        });
        Ok(Base {
            rt,
            context: Some(context),
            node: Some(node),
            spinner: Some(handle),
            stop,
        })
    }

    fn node_mut(&mut self) -> &mut Node {
        self.node.as_mut().expect("node exists until teardown")
    }

    fn publisher<M: serde::Serialize>(
        &mut self,
        topic: &str,
        pkg: &str,
        ty: &str,
        depth: usize,
    ) -> Result<(Publisher<M>, ros2_client::dds::rustdds::Topic), Ros2Error> {
        let name = topic_name(topic)?;
        let node = self.node_mut();
        let t = node
            .create_topic(&name, MessageTypeName::new(pkg, ty), &qos(depth))
            .map_err(create_err(format!("create topic {topic}")))?;
        let p = node
            .create_publisher(&t, None)
            .map_err(create_err(format!("create a publisher on {topic}")))?;
        Ok((p, t))
    }

    fn subscription<M: 'static>(
        &mut self,
        topic: &str,
        pkg: &str,
        ty: &str,
        depth: usize,
    ) -> Result<(Subscription<M>, ros2_client::dds::rustdds::Topic), Ros2Error> {
        let name = topic_name(topic)?;
        let node = self.node_mut();
        let t = node
            .create_topic(&name, MessageTypeName::new(pkg, ty), &qos(depth))
            .map_err(create_err(format!("create topic {topic}")))?;
        let s = node
            .create_subscription(&t, None)
            .map_err(create_err(format!("subscribe to {topic}")))?;
        Ok((s, t))
    }

    /// First step of the teardown: stop the spinner and await it.
    fn stop_spinner(&mut self) {
        if let Some(h) = self.spinner.take() {
            if let Some(node) = self.node.as_ref() {
                node.stop_spinner();
            }
            let _ = self
                .rt
                .block_on(async { tokio::time::timeout(Duration::from_secs(2), h).await });
        }
    }

    /// Last step of the teardown, after the caller dropped its endpoints and topics: the node,
    /// then the context (and with it the participant).
    fn drop_node_and_context(&mut self) {
        self.node = None;
        self.context = None;
    }
}

impl Drop for Base {
    /// Also when a node's start failed half way: spinner, node, context, then the runtime.
    fn drop(&mut self) {
        self.stop_spinner();
        self.drop_node_and_context();
    }
}

/// Waits up to `timeout` for one sample on `sub`, or for a stop request.
fn recv_one<M: 'static + serde::de::DeserializeOwned>(
    rt: &tokio::runtime::Runtime,
    sub: &Subscription<M>,
    stop: &StopSignal,
    timeout: Duration,
) -> Option<ros2_client::ReadResult<(M, MessageInfo)>> {
    match sub.take() {
        Ok(Some(x)) => return Some(Ok(x)),
        Err(e) => return Some(Err(e)),
        Ok(None) => {}
    }
    if stop.is_set() {
        return None;
    }
    rt.block_on(async {
        tokio::select! {
            r = sub.async_take() => Some(r),
            _ = stop.notified() => None,
            _ = tokio::time::sleep(timeout) => None,
        }
    })
}

/// One received rig sample.
#[derive(Debug, Clone)]
pub struct Received {
    pub sample: RigSample,
    /// When DDS received it, ns since the Unix epoch (the process's wall clock if unknown).
    pub receive_time_ns: u64,
    /// The writer's DDS source timestamp, ns since the Unix epoch.
    pub source_time_ns: Option<u64>,
}

/// The twin's side of the bus. See the [module docs](self).
pub struct TwinNode {
    samples: Option<Subscription<RigSample>>,
    prediction: Option<Publisher<TwinPrediction>>,
    residual: Option<Publisher<Residual>>,
    diagnostics: Option<Publisher<Diagnostics>>,
    topics: Vec<ros2_client::dds::rustdds::Topic>,
    base: Base,
    names: Topics,
    last_seq: HashMap<Gid, i64>,
    lost: u64,
    read_errors: u64,
    publish_errors: u64,
    done: bool,
}

impl TwinNode {
    /// Join domain `opts.domain_id` as node `<namespace>/evdp_twin` and create the endpoints.
    pub fn start(opts: &Ros2Options) -> Result<TwinNode, Ros2Error> {
        let mut base = Base::start(opts, "evdp_twin")?;
        let t = &opts.topics;
        let (samples, t0) =
            base.subscription::<RigSample>(&t.rig_sample, "evdp_msgs", "RigSample", opts.depth)?;
        let (prediction, t1) = base.publisher::<TwinPrediction>(
            &t.twin_prediction,
            "evdp_msgs",
            "TwinPrediction",
            opts.depth,
        )?;
        let (residual, t2) =
            base.publisher::<Residual>(&t.twin_residual, "evdp_msgs", "Residual", opts.depth)?;
        let (diagnostics, t3) = base.publisher::<Diagnostics>(
            &t.twin_diagnostics,
            "evdp_msgs",
            "Diagnostics",
            opts.depth,
        )?;
        Ok(TwinNode {
            samples: Some(samples),
            prediction: Some(prediction),
            residual: Some(residual),
            diagnostics: Some(diagnostics),
            topics: vec![t0, t1, t2, t3],
            base,
            names: opts.topics.clone(),
            last_seq: HashMap::new(),
            lost: 0,
            read_errors: 0,
            publish_errors: 0,
            done: false,
        })
    }

    /// SIGINT/SIGTERM watcher.
    pub fn stop_signal(&self) -> StopSignal {
        self.base.stop.clone()
    }

    /// Samples the sequence numbers say were lost (reader cache overwritten, or never arrived).
    pub fn samples_lost(&self) -> u64 {
        self.lost
    }

    /// Samples that could not be read (e.g. a peer publishing another type under the name).
    pub fn read_errors(&self) -> u64 {
        self.read_errors
    }

    /// Publications that failed (e.g. the reliable send window stayed full).
    pub fn publish_errors(&self) -> u64 {
        self.publish_errors
    }

    /// Matched remote writers of rig samples.
    pub fn sample_publishers(&self) -> usize {
        match (self.samples.as_ref(), self.base.node.as_ref()) {
            (Some(s), Some(n)) => s.get_publisher_count(n),
            _ => 0,
        }
    }

    fn accept(&mut self, r: ros2_client::ReadResult<(RigSample, MessageInfo)>) -> Option<Received> {
        match r {
            Ok((sample, info)) => {
                let seq = info.sequence_number();
                let last = self.last_seq.insert(info.publisher_gid(), seq);
                if let Some(prev) = last {
                    if seq > prev + 1 {
                        self.lost += (seq - prev - 1) as u64;
                    }
                }
                let ns = |t: ros2_client::ROSTime| u64::try_from(t.to_nanos()).ok();
                Some(Received {
                    sample,
                    receive_time_ns: info
                        .received_timestamp()
                        .and_then(ns)
                        .unwrap_or_else(now_ns),
                    source_time_ns: info.source_timestamp().and_then(ns),
                })
            }
            Err(_) => {
                self.read_errors += 1;
                None
            }
        }
    }

    /// The next sample: waits up to `timeout`, returns `None` on timeout or when a stop is
    /// requested (check [`StopSignal::is_set`]).
    pub fn recv(&mut self, timeout: Duration) -> Option<Received> {
        let r = match self.samples.as_ref() {
            Some(s) => recv_one(&self.base.rt, s, &self.base.stop, timeout)?,
            None => return None,
        };
        self.accept(r)
    }

    /// A sample already received, without waiting (for draining at the end).
    pub fn try_recv(&mut self) -> Option<Received> {
        loop {
            let r = match self.samples.as_ref()?.take() {
                Ok(Some(x)) => Ok(x),
                Ok(None) => return None,
                Err(e) => Err(e),
            };
            if let Some(x) = self.accept(r) {
                return Some(x);
            }
        }
    }

    /// Publish a prediction; `false` (and counted) when DDS refused it or the node is shut down.
    pub fn publish_prediction(&mut self, p: TwinPrediction) -> bool {
        publish_counted(self.prediction.as_ref(), p, &mut self.publish_errors)
    }

    /// Publish a residual; `false` (and counted) when DDS refused it or the node is shut down.
    pub fn publish_residual(&mut self, r: Residual) -> bool {
        publish_counted(self.residual.as_ref(), r, &mut self.publish_errors)
    }

    /// Publish diagnostics; `false` (and counted) when DDS refused it or the node is shut down.
    pub fn publish_diagnostics(&mut self, d: Diagnostics) -> bool {
        publish_counted(self.diagnostics.as_ref(), d, &mut self.publish_errors)
    }

    /// Topic names in use.
    pub fn topics(&self) -> &Topics {
        &self.names
    }

    /// Orderly teardown (see the [module docs](self)). Idempotent; `Drop` calls it too.
    pub fn shutdown(&mut self) {
        if self.done {
            return;
        }
        self.done = true;
        self.base.stop_spinner();
        self.samples = None;
        self.prediction = None;
        self.residual = None;
        self.diagnostics = None;
        self.topics.clear();
        self.base.drop_node_and_context();
    }
}

impl Drop for TwinNode {
    fn drop(&mut self) {
        self.shutdown();
    }
}

/// A protocol command received on `/evdp/rig/command` (`std_msgs/msg/String`).
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum RigCommand {
    /// `start PROTOCOL` (or `protocol PROTOCOL`): run PROTOCOL from its beginning now.
    Start(String),
    /// `stop`: end the run (as SIGINT does).
    Stop,
    /// Anything else (ignored, reported).
    Unknown(String),
}

impl RigCommand {
    /// Parse a command text (case-insensitive keyword, whitespace separated).
    pub fn parse(text: &str) -> RigCommand {
        let mut it = text.split_whitespace();
        match (
            it.next().map(str::to_ascii_lowercase).as_deref(),
            it.next(),
            it.next(),
        ) {
            (Some("stop"), None, _) => RigCommand::Stop,
            (Some("start" | "protocol"), Some(p), None) => RigCommand::Start(p.to_string()),
            _ => RigCommand::Unknown(text.to_string()),
        }
    }
}

/// The emulated rig's side of the bus. See the [module docs](self).
pub struct RigNode {
    samples: Option<Publisher<RigSample>>,
    commands: Option<Subscription<String>>,
    topics: Vec<ros2_client::dds::rustdds::Topic>,
    base: Base,
    publish_errors: u64,
    done: bool,
}

impl RigNode {
    /// Join domain `opts.domain_id` as node `<namespace>/evdp_rig_emulator`.
    pub fn start(opts: &Ros2Options) -> Result<RigNode, Ros2Error> {
        let mut base = Base::start(opts, "evdp_rig_emulator")?;
        let (samples, t0) = base.publisher::<RigSample>(
            &opts.topics.rig_sample,
            "evdp_msgs",
            "RigSample",
            opts.depth,
        )?;
        let (commands, t1) = base.subscription::<String>(
            &opts.topics.rig_command,
            "std_msgs",
            "String",
            opts.depth,
        )?;
        Ok(RigNode {
            samples: Some(samples),
            commands: Some(commands),
            topics: vec![t0, t1],
            base,
            publish_errors: 0,
            done: false,
        })
    }

    /// SIGINT/SIGTERM watcher.
    pub fn stop_signal(&self) -> StopSignal {
        self.base.stop.clone()
    }

    /// Matched remote readers of rig samples.
    pub fn sample_subscribers(&self) -> usize {
        match (self.samples.as_ref(), self.base.node.as_ref()) {
            (Some(p), Some(n)) => p.get_subscription_count(n),
            _ => 0,
        }
    }

    /// Publications that failed.
    pub fn publish_errors(&self) -> u64 {
        self.publish_errors
    }

    /// Publish one sample; `false` (and counted) when DDS refused it or the node is shut down.
    pub fn publish_sample(&mut self, s: RigSample) -> bool {
        publish_counted(self.samples.as_ref(), s, &mut self.publish_errors)
    }

    /// A command received since the last call, without waiting.
    pub fn try_command(&mut self) -> Option<RigCommand> {
        match self.commands.as_ref()?.take() {
            Ok(Some((text, _))) => Some(RigCommand::parse(&text)),
            _ => None,
        }
    }

    /// Sleep up to `d`, returning early on a stop request; `true` when stopped.
    pub fn sleep(&self, d: Duration) -> bool {
        if self.base.stop.is_set() {
            return true;
        }
        if d.is_zero() {
            return false;
        }
        // short waits: a plain sleep is more precise than the runtime's millisecond timer
        if d <= Duration::from_millis(2) {
            std::thread::sleep(d);
            return self.base.stop.is_set();
        }
        let stop = &self.base.stop;
        self.base.rt.block_on(async {
            tokio::select! {
                _ = stop.notified() => {}
                _ = tokio::time::sleep(d.saturating_sub(Duration::from_millis(1))) => {}
            }
        });
        stop.is_set()
    }

    /// Orderly teardown. Idempotent; `Drop` calls it too.
    pub fn shutdown(&mut self) {
        if self.done {
            return;
        }
        self.done = true;
        self.base.stop_spinner();
        self.samples = None;
        self.commands = None;
        self.topics.clear();
        self.base.drop_node_and_context();
    }
}

impl Drop for RigNode {
    fn drop(&mut self) {
        self.shutdown();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_publish_without_a_publisher_is_a_counted_failure() {
        // `shutdown` drops every publisher (sets it to None): a publish after it must be
        // reported and counted, never taken as sent. (With a live publisher the same helper
        // runs in the namespace tests, tests/ros2_netns.rs.)
        let mut errors = 0;
        assert!(!publish_counted::<Diagnostics>(
            None,
            Diagnostics::default(),
            &mut errors
        ));
        assert!(!publish_counted::<Residual>(
            None,
            Residual::default(),
            &mut errors
        ));
        assert_eq!(errors, 2);
    }

    #[test]
    fn bus_spellings_give_domains() {
        assert_eq!(domain_for_bus("ros2", None).unwrap(), Some(0));
        assert_eq!(domain_for_bus("ros2", Some("")).unwrap(), Some(0));
        assert_eq!(domain_for_bus("ros2", Some(" 42 ")).unwrap(), Some(42));
        assert_eq!(
            domain_for_bus("ros2:7", Some("42")).unwrap(),
            Some(7),
            "the suffix wins"
        );
        assert_eq!(domain_for_bus("ros2:232", None).unwrap(), Some(232));
        assert_eq!(domain_for_bus("can:vcan0", Some("x")).unwrap(), None);
        assert_eq!(domain_for_bus("none", None).unwrap(), None);
        for bad in [
            "ros2:",
            "ros2:233",
            "ros2:-1",
            "ros2:x",
            "ros2:1.5",
            "ros2:+3",
            "ros2: 3",
            "ros2:99999",
        ] {
            let e = domain_for_bus(bad, None).expect_err(bad).to_string();
            assert!(e.contains(bad) && e.contains("232"), "{e}");
        }
        let e = domain_for_bus("ros2", Some("300"))
            .expect_err("env")
            .to_string();
        assert!(e.contains("ROS_DOMAIN_ID") && e.contains("300"), "{e}");
    }

    #[test]
    fn commands_parse() {
        assert_eq!(RigCommand::parse("stop"), RigCommand::Stop);
        assert_eq!(
            RigCommand::parse(" START flow-angle "),
            RigCommand::Start("flow-angle".into())
        );
        assert_eq!(
            RigCommand::parse("protocol all"),
            RigCommand::Start("all".into())
        );
        assert!(matches!(RigCommand::parse("start"), RigCommand::Unknown(_)));
        assert!(matches!(RigCommand::parse("dance"), RigCommand::Unknown(_)));
    }

    #[test]
    fn qos_is_reliable_volatile_keep_last_100() {
        let q = qos(QOS_DEPTH);
        assert!(matches!(
            q.reliability,
            ros2_client::qos::Reliability::Reliable { .. }
        ));
        assert_eq!(q.durability, Durability::Volatile);
        assert_eq!(q.history, History::KeepLast { depth: 100 });
    }
}

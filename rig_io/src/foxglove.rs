//! A live view in Foxglove without ROS: the Foxglove WebSocket protocol served by the
//! `foxglove` crate (the Foxglove SDK's server), carrying the same topics, the same `ros2msg`
//! schemas and the same CDR payloads (encapsulation header included) as the MCAP files the
//! program writes (CONTRACT.md section 5, "Foxglove").
//!
//! [`FoxgloveSink`] is the whole interface for a loop: [`FoxgloveSink::start`] declares the
//! channels (topic, ROS 2 type name, full `ros2msg` schema text) and binds the server;
//! [`FoxgloveSink::publish`] hands one encoded message over and never waits:
//!
//! - nothing is copied or queued for a topic no client has subscribed to (a server nobody
//!   watches costs the twin a relaxed atomic load per message);
//! - otherwise the payload goes into a bounded queue (`queue_capacity` messages) read by the
//!   server's own thread; a full queue drops the message and counts it
//!   ([`FoxgloveStats::dropped`]).
//!
//! The server thread logs each message with its stamp as the log time and broadcasts the
//! latest stamp as the server time (capability `time`, at most 20 times a wall-clock second),
//! so the Foxglove app's clock follows the recording, at any replay speed. Behind the queue the
//! server keeps a backlog per client (`message_backlog_size`, 1024 messages by default); a
//! client that reads slower than that loses the oldest messages there (the crate logs it; it
//! does not count them), so `sent` is what was handed to the server for subscribed clients.
//!
//! The server binds the address it is given; the CLI's default is loopback
//! ([`DEFAULT_ADDR`]). Port 0 picks a free port ([`FoxgloveSink::local_addr`] tells which).

use foxglove::websocket::{Capability, ChannelView, Client, ServerListener};
use foxglove::{Context, PartialMetadata, RawChannel, Schema, WebSocketServer};
use recordings::msgs::RosMessage;
use std::net::SocketAddr;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc;
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// The address `--foxglove` serves on when given without one: loopback, Foxglove's port.
pub const DEFAULT_ADDR: &str = "127.0.0.1:8765";
/// Messages the queue between the loop and the server holds by default.
pub const DEFAULT_QUEUE: usize = 8192;
/// Fewest and most messages [`FoxgloveOptions::queue_capacity`] accepts.
pub const QUEUE_RANGE: (usize, usize) = (1, 1 << 20);
/// The server time is broadcast at most this often (wall clock).
const TIME_INTERVAL: Duration = Duration::from_millis(50);

/// Errors of the Foxglove server.
#[derive(Debug, thiserror::Error)]
pub enum FoxgloveError {
    #[error("--foxglove {value}: expected HOST:PORT with a port from 0 to 65535 (e.g. {DEFAULT_ADDR}; port 0 picks a free one)")]
    BadAddress { value: String },
    #[error("foxglove queue of {value} messages: expected from {} to {}", QUEUE_RANGE.0, QUEUE_RANGE.1)]
    BadQueue { value: usize },
    #[error("foxglove channel {topic} declared twice")]
    DuplicateTopic { topic: String },
    #[error("foxglove channel {topic} ({type_name}): cannot be created")]
    Channel {
        topic: String,
        type_name: String,
        #[source]
        source: foxglove::FoxgloveError,
    },
    #[error("foxglove server on {addr}: cannot start")]
    Start {
        addr: String,
        #[source]
        source: foxglove::FoxgloveError,
    },
    #[error("foxglove server on {addr}: its thread cannot be started")]
    Thread {
        addr: String,
        #[source]
        source: std::io::Error,
    },
    #[error("foxglove server on {addr}: its thread ended before the server started")]
    ThreadGone { addr: String },
}

/// One channel the server advertises: the topic, its ROS 2 type name (`pkg/msg/Type`) and the
/// full `ros2msg` schema text (dependencies included), as in the MCAP file.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ChannelSpec {
    pub topic: String,
    pub type_name: String,
    pub schema_text: String,
}

impl ChannelSpec {
    /// The channel of message type `M` on `topic`.
    pub fn of<M: RosMessage>(topic: &str) -> Self {
        ChannelSpec {
            topic: topic.to_string(),
            type_name: M::TYPE_NAME.to_string(),
            schema_text: M::schema_text(),
        }
    }
}

/// Where and how to serve.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FoxgloveOptions {
    /// Host name or address to bind (e.g. `127.0.0.1`).
    pub host: String,
    /// TCP port; 0 picks a free one.
    pub port: u16,
    /// Messages the queue between the loop and the server holds ([`QUEUE_RANGE`]).
    pub queue_capacity: usize,
    /// Messages the server keeps per client before dropping the oldest (the crate's
    /// `message_backlog_size`).
    pub client_backlog: usize,
    /// The server name advertised to clients.
    pub name: String,
}

impl FoxgloveOptions {
    /// Options for `HOST:PORT` (`[v6addr]:PORT` for IPv6), with the default queue sizes.
    pub fn parse(addr: &str) -> Result<Self, FoxgloveError> {
        let bad = || FoxgloveError::BadAddress {
            value: addr.to_string(),
        };
        let (host, port) = addr.rsplit_once(':').ok_or_else(bad)?;
        let port: u16 = port.parse().map_err(|_| bad())?;
        let host = host
            .strip_prefix('[')
            .and_then(|h| h.strip_suffix(']'))
            .unwrap_or(host);
        if host.is_empty() || host.contains(char::is_whitespace) {
            return Err(bad());
        }
        Ok(FoxgloveOptions {
            host: host.to_string(),
            port,
            queue_capacity: DEFAULT_QUEUE,
            client_backlog: 1024,
            name: "evdp".to_string(),
        })
    }

    fn addr(&self) -> String {
        if self.host.contains(':') {
            format!("[{}]:{}", self.host, self.port)
        } else {
            format!("{}:{}", self.host, self.port)
        }
    }
}

/// What a sink did, for the diagnostics and the `--summary` JSON (`foxglove` block).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct FoxgloveStats {
    /// Clients connected now ([`FoxgloveSink::finish`]: when the run ended, before the server
    /// stopped).
    pub clients: u64,
    /// Most clients connected at once.
    pub clients_max: u64,
    /// Messages handed to [`FoxgloveSink::publish`].
    pub published: u64,
    /// Messages the server logged for at least one subscribed client.
    pub sent: u64,
    /// Messages dropped because the queue to the server was full.
    pub dropped: u64,
    /// Messages on a topic the sink was not started with (not sent).
    pub unknown_topic: u64,
}

#[derive(Default)]
struct Shared {
    /// per channel: subscriptions (all clients)
    subscribed: Vec<AtomicU64>,
    topics: Vec<String>,
    clients: AtomicU64,
    clients_max: AtomicU64,
    published: AtomicU64,
    sent: AtomicU64,
    dropped: AtomicU64,
    unknown: AtomicU64,
    /// latest stamp published, ns (0: none yet)
    now_ns: AtomicU64,
    /// a client has subscribed to something since start
    any_subscription: AtomicBool,
    /// how long the server thread waits for clients to read their backlog before it stops
    linger_ms: AtomicU64,
}

impl Shared {
    fn index(&self, topic: &str) -> Option<usize> {
        self.topics.iter().position(|t| t == topic)
    }
}

struct Listener(Arc<Shared>);

impl ServerListener for Listener {
    fn on_subscribe(&self, _client: Client, channel: ChannelView) {
        if let Some(i) = self.0.index(channel.topic()) {
            self.0.subscribed[i].fetch_add(1, Ordering::AcqRel);
            self.0.any_subscription.store(true, Ordering::Release);
        }
    }
    fn on_unsubscribe(&self, _client: Client, channel: ChannelView) {
        if let Some(i) = self.0.index(channel.topic()) {
            let _ = self.0.subscribed[i]
                .fetch_update(Ordering::AcqRel, Ordering::Acquire, |n| n.checked_sub(1));
        }
    }
    fn on_client_connect(&self) {
        let n = self.0.clients.fetch_add(1, Ordering::AcqRel) + 1;
        self.0.clients_max.fetch_max(n, Ordering::AcqRel);
    }
    fn on_client_disconnect(&self) {
        let _ = self
            .0
            .clients
            .fetch_update(Ordering::AcqRel, Ordering::Acquire, |n| n.checked_sub(1));
    }
}

struct Item {
    channel: usize,
    stamp_ns: u64,
    data: Vec<u8>,
}

/// See the module documentation.
pub struct FoxgloveSink {
    tx: Option<mpsc::SyncSender<Item>>,
    shared: Arc<Shared>,
    worker: Option<JoinHandle<()>>,
    local_addr: SocketAddr,
}

impl FoxgloveSink {
    /// Start the server on its own thread (and the crate's tokio runtime) with `channels`
    /// advertised; returns once it listens (or with the error binding gave).
    pub fn start(opts: &FoxgloveOptions, channels: &[ChannelSpec]) -> Result<Self, FoxgloveError> {
        let (lo, hi) = QUEUE_RANGE;
        if !(lo..=hi).contains(&opts.queue_capacity) {
            return Err(FoxgloveError::BadQueue {
                value: opts.queue_capacity,
            });
        }
        for (i, c) in channels.iter().enumerate() {
            if channels[..i].iter().any(|d| d.topic == c.topic) {
                return Err(FoxgloveError::DuplicateTopic {
                    topic: c.topic.clone(),
                });
            }
        }
        let shared = Arc::new(Shared {
            subscribed: channels.iter().map(|_| AtomicU64::new(0)).collect(),
            topics: channels.iter().map(|c| c.topic.clone()).collect(),
            ..Shared::default()
        });
        let addr = opts.addr();
        let (tx, rx) = mpsc::sync_channel::<Item>(opts.queue_capacity);
        let (started_tx, started_rx) = mpsc::channel::<Result<SocketAddr, FoxgloveError>>();
        let worker = {
            let shared = Arc::clone(&shared);
            let opts = opts.clone();
            let channels = channels.to_vec();
            let label = addr.clone();
            std::thread::Builder::new()
                .name("evdp-foxglove".into())
                .spawn(move || serve(opts, channels, shared, rx, started_tx, label))
                .map_err(|source| FoxgloveError::Thread {
                    addr: addr.clone(),
                    source,
                })?
        };
        match started_rx.recv() {
            Ok(Ok(local_addr)) => Ok(FoxgloveSink {
                tx: Some(tx),
                shared,
                worker: Some(worker),
                local_addr,
            }),
            Ok(Err(e)) => {
                let _ = worker.join();
                Err(e)
            }
            Err(_) => {
                let _ = worker.join();
                Err(FoxgloveError::ThreadGone { addr })
            }
        }
    }

    /// The address the server listens on (the port chosen when started with port 0).
    pub fn local_addr(&self) -> SocketAddr {
        self.local_addr
    }

    /// Publish one CDR payload (with its encapsulation header, as in the MCAP file) on `topic`
    /// with `stamp_ns` (ns since the Unix epoch) as its log time and the server time. Never
    /// waits; see the module documentation for what is dropped and counted.
    pub fn publish(&self, topic: &str, stamp_ns: u64, cdr: &[u8]) {
        self.publish_encoded(topic, stamp_ns, |buf| {
            buf.extend_from_slice(cdr);
            true
        });
    }

    /// Hand one message to the server thread's bounded queue (full: dropped, counted).
    fn enqueue(&self, channel: usize, stamp_ns: u64, data: Vec<u8>) {
        let item = Item {
            channel,
            stamp_ns,
            data,
        };
        let sent = self.tx.as_ref().is_some_and(|tx| tx.try_send(item).is_ok());
        if !sent {
            self.shared.dropped.fetch_add(1, Ordering::Relaxed);
        }
    }

    /// Encode `msg` and [`publish`](Self::publish) it, only when a client is subscribed to
    /// `topic` (no encoding otherwise). A message that does not encode is counted as dropped.
    pub fn publish_message<M: RosMessage>(&self, topic: &str, stamp_ns: u64, msg: &M) {
        self.publish_encoded(topic, stamp_ns, |buf| msg.encode_into(buf).is_ok());
    }

    /// Count the message, and only when a client is subscribed to `topic` (checked once),
    /// let `encode` write its CDR bytes and queue them; `encode` returning false counts the
    /// message as dropped. Without a subscriber nothing is encoded or copied.
    pub fn publish_encoded(
        &self,
        topic: &str,
        stamp_ns: u64,
        encode: impl FnOnce(&mut Vec<u8>) -> bool,
    ) {
        let s = &*self.shared;
        s.published.fetch_add(1, Ordering::Relaxed);
        s.now_ns.fetch_max(stamp_ns, Ordering::Relaxed);
        let Some(channel) = s.index(topic) else {
            s.unknown.fetch_add(1, Ordering::Relaxed);
            return;
        };
        if s.subscribed[channel].load(Ordering::Relaxed) == 0 {
            return;
        }
        let mut data = Vec::with_capacity(256);
        if !encode(&mut data) {
            s.dropped.fetch_add(1, Ordering::Relaxed);
            return;
        }
        self.enqueue(channel, stamp_ns, data);
    }

    /// Whether a client is subscribed to `topic` now.
    pub fn is_subscribed(&self, topic: &str) -> bool {
        self.shared
            .index(topic)
            .is_some_and(|i| self.shared.subscribed[i].load(Ordering::Relaxed) > 0)
    }

    /// Wait until a client has subscribed to every advertised channel, or (after its first
    /// subscription) `settle` has passed, or `stopped()` is true; at most `timeout` (`None`:
    /// no limit). Returns whether a client subscribed.
    pub fn wait_for_subscriber(
        &self,
        timeout: Option<Duration>,
        settle: Duration,
        stopped: &dyn Fn() -> bool,
    ) -> bool {
        let t0 = Instant::now();
        let mut first: Option<Instant> = None;
        loop {
            let s = &*self.shared;
            if s.any_subscription.load(Ordering::Acquire) {
                let f = *first.get_or_insert_with(Instant::now);
                let all = s.subscribed.iter().all(|n| n.load(Ordering::Acquire) > 0);
                if all || f.elapsed() >= settle {
                    return true;
                }
            }
            if stopped() || timeout.is_some_and(|t| t0.elapsed() >= t) {
                return s.any_subscription.load(Ordering::Acquire);
            }
            std::thread::sleep(Duration::from_millis(10));
        }
    }

    /// Counters so far.
    pub fn stats(&self) -> FoxgloveStats {
        let s = &*self.shared;
        FoxgloveStats {
            clients: s.clients.load(Ordering::Acquire),
            clients_max: s.clients_max.load(Ordering::Acquire),
            published: s.published.load(Ordering::Acquire),
            sent: s.sent.load(Ordering::Acquire),
            dropped: s.dropped.load(Ordering::Acquire),
            unknown_topic: s.unknown.load(Ordering::Acquire),
        }
    }

    /// Stop: the queue is drained into the server, connected clients get `linger` to read
    /// their backlog, then the server stops. Returns the final counters.
    pub fn finish(mut self, linger: Duration) -> FoxgloveStats {
        let clients = self.shared.clients.load(Ordering::Acquire);
        self.shutdown(linger);
        FoxgloveStats {
            clients,
            ..self.stats()
        }
    }

    fn shutdown(&mut self, linger: Duration) {
        // the server thread drains the queue, gives connected clients `linger`, then stops
        // the server
        let ms = u64::try_from(linger.as_millis()).unwrap_or(u64::MAX);
        self.shared.linger_ms.store(ms, Ordering::Release);
        drop(self.tx.take());
        if let Some(w) = self.worker.take() {
            let _ = w.join();
        }
    }
}

impl Drop for FoxgloveSink {
    fn drop(&mut self) {
        if self.tx.is_some() || self.worker.is_some() {
            self.shutdown(Duration::ZERO);
        }
    }
}

fn serve(
    opts: FoxgloveOptions,
    specs: Vec<ChannelSpec>,
    shared: Arc<Shared>,
    rx: mpsc::Receiver<Item>,
    started: mpsc::Sender<Result<SocketAddr, FoxgloveError>>,
    addr: String,
) {
    let ctx = Context::new();
    let mut channels: Vec<Arc<RawChannel>> = Vec::with_capacity(specs.len());
    for c in &specs {
        let built = ctx
            .channel_builder(c.topic.as_str())
            .message_encoding(recordings::writer::MESSAGE_ENCODING)
            .schema(Schema::new(
                c.type_name.as_str(),
                recordings::writer::SCHEMA_ENCODING,
                c.schema_text.clone().into_bytes(),
            ))
            .build_raw();
        match built {
            Ok(ch) => channels.push(ch),
            Err(source) => {
                let _ = started.send(Err(FoxgloveError::Channel {
                    topic: c.topic.clone(),
                    type_name: c.type_name.clone(),
                    source,
                }));
                return;
            }
        }
    }
    let server = WebSocketServer::new()
        .name(opts.name.as_str())
        .bind(opts.host.as_str(), opts.port)
        .capabilities([Capability::Time])
        .message_backlog_size(opts.client_backlog.max(1))
        .listener(Arc::new(Listener(Arc::clone(&shared))))
        .context(&ctx)
        .start_blocking();
    let handle = match server {
        Ok(h) => h,
        Err(source) => {
            let _ = started.send(Err(FoxgloveError::Start { addr, source }));
            return;
        }
    };
    let local = match addr_of(&opts.host, handle.port()) {
        Some(a) => a,
        None => {
            let _ = started.send(Err(FoxgloveError::BadAddress { value: addr }));
            handle.stop().wait_blocking();
            return;
        }
    };
    let _ = started.send(Ok(local));
    let mut last_time = Instant::now();
    let mut last_stamp = 0u64;
    let broadcast = |force: bool, last_stamp: &mut u64, last_time: &mut Instant| {
        if force || last_time.elapsed() >= TIME_INTERVAL {
            let now = shared.now_ns.load(Ordering::Relaxed);
            if now != *last_stamp {
                handle.broadcast_time(now);
                *last_stamp = now;
            }
            *last_time = Instant::now();
        }
    };
    loop {
        match rx.recv_timeout(TIME_INTERVAL) {
            Ok(item) => {
                if let Some(ch) = channels.get(item.channel) {
                    if ch.has_sinks() {
                        ch.log_with_meta(
                            &item.data,
                            PartialMetadata {
                                log_time: Some(item.stamp_ns),
                            },
                        );
                        shared.sent.fetch_add(1, Ordering::Relaxed);
                    }
                }
            }
            Err(mpsc::RecvTimeoutError::Timeout) => {}
            Err(mpsc::RecvTimeoutError::Disconnected) => break,
        }
        broadcast(false, &mut last_stamp, &mut last_time);
    }
    broadcast(true, &mut last_stamp, &mut last_time);
    let linger = Duration::from_millis(shared.linger_ms.load(Ordering::Acquire));
    if linger > Duration::ZERO && shared.clients.load(Ordering::Acquire) > 0 {
        std::thread::sleep(linger);
    }
    handle.stop().wait_blocking();
}

fn addr_of(host: &str, port: u16) -> Option<SocketAddr> {
    use std::net::ToSocketAddrs;
    (host, port).to_socket_addrs().ok()?.next()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn addresses_parse_or_name_the_value() {
        let o = FoxgloveOptions::parse("127.0.0.1:8765").expect("v4");
        assert_eq!((o.host.as_str(), o.port), ("127.0.0.1", 8765));
        let o = FoxgloveOptions::parse("[::1]:0").expect("v6");
        assert_eq!((o.host.as_str(), o.port), ("::1", 0));
        assert_eq!(o.addr(), "[::1]:0");
        for bad in [
            "8765",
            "127.0.0.1:",
            "127.0.0.1:65536",
            ":8765",
            "host:-1",
            "a b:1",
        ] {
            let e = FoxgloveOptions::parse(bad).expect_err(bad).to_string();
            assert!(e.contains(bad), "{e}");
        }
    }
}

//! A [`Recorder`] on a thread of its own, for loops that must not wait for compression, chunk
//! flushes or the disk (`live`) or that want the writing on the second core (`replay`).
//!
//! Messages are CDR-encoded on the caller's thread (cheap) and handed over in batches through a
//! bounded queue, so memory stays bounded under any burst. [`ThreadedRecorder::push`] never
//! waits: when the queue is full the batch is dropped and its messages counted
//! ([`ThreadedRecorder::dropped`]); [`ThreadedRecorder::push_wait`] waits for room instead
//! (offline work, shutdown). Order is preserved, so the file is byte for byte what a
//! single-threaded writer would produce. The thread calls [`Recorder::tick`] when idle, so the
//! periodic flush happens even when messages stop. A write error stops the writing (the queue
//! keeps draining) and is returned by [`ThreadedRecorder::finish`].

use crate::msgs::RosMessage;
use crate::writer::Recorder;
use crate::{Error, Result};
use std::collections::HashMap;
use std::io::{Seek, Write};
use std::sync::mpsc;
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::Duration;

/// One encoded message for the writer thread.
struct Payload {
    topic: Arc<str>,
    type_name: Arc<str>,
    schema_text: Arc<str>,
    log_time_ns: u64,
    publish_time_ns: u64,
    data: Vec<u8>,
}

type Joined<W> = (Recorder<W>, Option<Error>);

/// A channel's topic, type name and schema text, shared by its payloads.
type ChannelInfo = (Arc<str>, Arc<str>, Arc<str>);

/// See the module documentation.
pub struct ThreadedRecorder<W: Write + Seek + Send + 'static> {
    tx: Option<mpsc::SyncSender<Vec<Payload>>>,
    handle: Option<JoinHandle<Joined<W>>>,
    batch: Vec<Payload>,
    batch_len: usize,
    /// topic -> (type name, schema text), so each is built once
    channels: HashMap<String, ChannelInfo>,
    dropped: u64,
    file: String,
}

impl<W: Write + Seek + Send + 'static> ThreadedRecorder<W> {
    /// Start the writer thread. `batch_len` messages are handed over at a time (1 for the
    /// lowest delay; a few hundred for throughput), at most `queue_batches` batches wait.
    pub fn start(rec: Recorder<W>, batch_len: usize, queue_batches: usize) -> Result<Self> {
        let file = rec.file().to_string();
        let (tx, rx) = mpsc::sync_channel::<Vec<Payload>>(queue_batches.max(1));
        let handle = std::thread::Builder::new()
            .name("evdp-recorder".into())
            .spawn(move || {
                let mut rec = rec;
                let mut err: Option<Error> = None;
                loop {
                    let batch = match rx.recv_timeout(Duration::from_millis(200)) {
                        Ok(b) => b,
                        Err(mpsc::RecvTimeoutError::Timeout) => {
                            if err.is_none() {
                                err = rec.tick().err();
                            }
                            continue;
                        }
                        Err(mpsc::RecvTimeoutError::Disconnected) => break,
                    };
                    if err.is_some() {
                        continue; // keep draining; the error is reported by finish
                    }
                    for p in batch {
                        if let Err(e) = rec.write_serialized(
                            &p.topic,
                            &p.type_name,
                            &p.schema_text,
                            p.log_time_ns,
                            p.publish_time_ns,
                            &p.data,
                        ) {
                            err = Some(e);
                            break;
                        }
                    }
                }
                (rec, err)
            })
            .map_err(|e| Error::Io {
                file: file.clone(),
                action: "starting the recorder thread",
                source: e,
            })?;
        let batch_len = batch_len.max(1);
        Ok(ThreadedRecorder {
            tx: Some(tx),
            handle: Some(handle),
            batch: Vec::with_capacity(batch_len),
            batch_len,
            channels: HashMap::new(),
            dropped: 0,
            file,
        })
    }

    /// Messages dropped so far: the queue was full, the writer had stopped, or (a bug in a
    /// message type) the message did not encode.
    pub fn dropped(&self) -> u64 {
        self.dropped
    }

    fn channel(
        &mut self,
        topic: &str,
        type_name: &str,
        schema_text: impl FnOnce() -> String,
    ) -> ChannelInfo {
        if let Some(c) = self.channels.get(topic) {
            if &*c.1 == type_name {
                return c.clone();
            }
        }
        let c: ChannelInfo = (
            Arc::from(topic),
            Arc::from(type_name),
            Arc::from(schema_text()),
        );
        self.channels.insert(topic.to_string(), c.clone());
        c
    }

    fn add(&mut self, p: Payload, wait: bool) {
        self.batch.push(p);
        if self.batch.len() >= self.batch_len {
            self.send_batch(wait);
        }
    }

    fn send_batch(&mut self, wait: bool) {
        if self.batch.is_empty() {
            return;
        }
        let b = std::mem::replace(&mut self.batch, Vec::with_capacity(self.batch_len));
        let n = b.len() as u64;
        let ok = match &self.tx {
            Some(tx) if wait => tx.send(b).is_ok(),
            Some(tx) => tx.try_send(b).is_ok(),
            None => false,
        };
        if !ok {
            self.dropped += n;
        }
    }

    fn payload<M: RosMessage>(
        &mut self,
        topic: &str,
        log_ns: u64,
        pub_ns: u64,
        msg: &M,
    ) -> Result<Payload> {
        let data = msg.encode().map_err(|source| Error::Encode {
            file: self.file.clone(),
            topic: topic.to_string(),
            source,
        })?;
        let (topic, type_name, schema_text) = self.channel(topic, M::TYPE_NAME, M::schema_text);
        Ok(Payload {
            topic,
            type_name,
            schema_text,
            log_time_ns: log_ns,
            publish_time_ns: pub_ns,
            data,
        })
    }

    /// Queue a message without waiting (dropped and counted when the queue is full).
    pub fn push<M: RosMessage>(
        &mut self,
        topic: &str,
        log_ns: u64,
        pub_ns: u64,
        msg: &M,
    ) -> Result<()> {
        self.queue(topic, log_ns, pub_ns, msg, false)
    }

    /// Queue a message, waiting for room.
    pub fn push_wait<M: RosMessage>(
        &mut self,
        topic: &str,
        log_ns: u64,
        pub_ns: u64,
        msg: &M,
    ) -> Result<()> {
        self.queue(topic, log_ns, pub_ns, msg, true)
    }

    /// [`push`](Self::push) (`wait` false) or [`push_wait`](Self::push_wait) (`wait` true).
    pub fn queue<M: RosMessage>(
        &mut self,
        topic: &str,
        log_ns: u64,
        pub_ns: u64,
        msg: &M,
        wait: bool,
    ) -> Result<()> {
        // a message that does not encode is lost too: count it with the drops
        let p = self
            .payload(topic, log_ns, pub_ns, msg)
            .inspect_err(|_| self.dropped += 1)?;
        self.add(p, wait);
        Ok(())
    }

    /// Queue an already encoded payload (a recorded message copied through), waiting for room.
    pub fn push_serialized_wait(
        &mut self,
        topic: &str,
        type_name: &str,
        schema_text: &str,
        log_ns: u64,
        pub_ns: u64,
        data: Vec<u8>,
    ) {
        let (topic, type_name, schema_text) =
            self.channel(topic, type_name, || schema_text.to_string());
        self.add(
            Payload {
                topic,
                type_name,
                schema_text,
                log_time_ns: log_ns,
                publish_time_ns: pub_ns,
                data,
            },
            true,
        );
    }

    /// Write everything queued and stop the thread; the recorder comes back for
    /// [`Recorder::finish`], with the number of dropped messages. A write error of the thread
    /// is returned instead.
    pub fn finish(mut self) -> Result<(Recorder<W>, u64)> {
        self.send_batch(true);
        self.tx = None;
        let file = self.file.clone();
        let h = self.handle.take().ok_or_else(|| Error::Thread {
            file: file.clone(),
            detail: "already finished".into(),
        })?;
        let (rec, err) = h.join().map_err(|_| Error::Thread {
            file,
            detail: "the writer thread panicked".into(),
        })?;
        match err {
            Some(e) => Err(e),
            None => Ok((rec, self.dropped)),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::msgs::{Header, RigSample};
    use crate::writer::{EvdpMetadata, RecorderOptions};
    use std::io::Cursor;

    fn sample(k: u64) -> RigSample {
        RigSample {
            header: Header::new(1_000 + k, "rig"),
            swash_angle: k as f64,
            ..Default::default()
        }
    }

    fn recorder() -> Recorder<Cursor<Vec<u8>>> {
        let opts = RecorderOptions {
            flush_wall_interval: None,
            ..Default::default()
        };
        Recorder::new(
            Cursor::new(Vec::new()),
            "t.mcap",
            &EvdpMetadata::default(),
            opts,
        )
        .expect("rec")
    }

    #[test]
    fn threaded_output_is_byte_identical_to_direct_writes() {
        let mut direct = recorder();
        for k in 0..5000 {
            direct
                .write("/evdp/rig/sample", 10 + k, 1000 + k, &sample(k))
                .expect("w");
        }
        let (_, want) = direct.finish_into_inner().expect("finish");
        let mut t = ThreadedRecorder::start(recorder(), 64, 4).expect("start");
        for k in 0..5000 {
            t.push_wait("/evdp/rig/sample", 10 + k, 1000 + k, &sample(k))
                .expect("push");
        }
        let (rec, dropped) = t.finish().expect("finish");
        assert_eq!(dropped, 0);
        let (summary, got) = rec.finish_into_inner().expect("finish");
        assert_eq!(summary.messages, 5000);
        assert!(got.get_ref() == want.get_ref(), "files differ");
    }

    /// A stream that stalls on every write (a slow disk).
    struct Slow(Cursor<Vec<u8>>);
    impl Write for Slow {
        fn write(&mut self, b: &[u8]) -> std::io::Result<usize> {
            std::thread::sleep(Duration::from_millis(2));
            self.0.write(b)
        }
        fn flush(&mut self) -> std::io::Result<()> {
            self.0.flush()
        }
    }
    impl Seek for Slow {
        fn seek(&mut self, p: std::io::SeekFrom) -> std::io::Result<u64> {
            self.0.seek(p)
        }
    }

    #[test]
    fn a_full_queue_drops_and_counts_never_blocks() {
        let opts = RecorderOptions {
            chunk_size: 256, // a chunk (and so a stalled write) every few messages
            ..Default::default()
        };
        let rec = Recorder::new(
            Slow(Cursor::new(Vec::new())),
            "slow.mcap",
            &EvdpMetadata::default(),
            opts,
        )
        .expect("rec");
        let mut t = ThreadedRecorder::start(rec, 1, 2).expect("start");
        let t0 = std::time::Instant::now();
        for k in 0..2000 {
            t.push("/evdp/rig/sample", 10 + k, 1000 + k, &sample(k))
                .expect("push");
        }
        assert!(
            t0.elapsed() < Duration::from_millis(500),
            "push waited: {:?}",
            t0.elapsed()
        );
        let dropped = t.dropped();
        let (rec, _) = t.finish().expect("finish");
        assert!(dropped > 0, "nothing dropped");
        let (summary, _) = rec.finish_into_inner().expect("finish");
        assert_eq!(summary.messages + dropped, 2000);
    }
}

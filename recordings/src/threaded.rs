//! A [`Recorder`] on a thread of its own, for loops that must not wait for compression, chunk
//! flushes or the disk (`live`) or that want the writing on the second core (`replay`,
//! `import`).
//!
//! Messages are CDR-encoded on the caller's thread (cheap) and handed over in batches through a
//! bounded queue, so memory stays bounded under any burst. A batch is one buffer of payload
//! bytes and a list of (channel, times, end offset): no allocation and no shared counter per
//! message, and emptied batches come back from the writer thread to be filled again.
//! [`ThreadedRecorder::push`] never waits: when the queue is full the batch is dropped and its
//! messages counted ([`ThreadedRecorder::dropped`]); [`ThreadedRecorder::push_wait`] waits for
//! room instead (offline work, shutdown). Order is preserved, so the file is byte for byte what
//! a single-threaded writer would produce. The thread calls [`Recorder::tick`] when idle, so the
//! periodic flush happens even when messages stop. A write error stops the writing (the queue
//! keeps draining) and is returned by [`ThreadedRecorder::finish`].

use crate::msgs::RosMessage;
use crate::writer::Recorder;
use crate::{Error, Result};
use std::io::{Seek, Write};
use std::sync::mpsc;
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::Duration;

/// One message of a batch: its channel (index into the channel table), times, and where its
/// payload ends in the batch's buffer (it starts where the previous one ended).
struct Slot {
    channel: usize,
    log_time_ns: u64,
    publish_time_ns: u64,
    end: usize,
}

/// Messages handed over together.
#[derive(Default)]
struct Batch {
    slots: Vec<Slot>,
    data: Vec<u8>,
}

impl Batch {
    fn clear(&mut self) {
        self.slots.clear();
        self.data.clear();
    }
}

/// A channel as the caller named it: topic, type name, schema text.
struct ChannelDef {
    topic: String,
    type_name: String,
    schema_text: String,
}

/// Channel table, appended by the caller on a (topic, type) it had not used, read by the
/// writer thread on a channel index it had not seen: taken once per channel, not per message.
type ChannelTable = Arc<Mutex<Vec<ChannelDef>>>;

type Joined<W> = (Recorder<W>, Option<Error>);

/// Batches emptied by the writer, kept for refilling (a few: beyond that they are freed).
const SPARE_BATCHES: usize = 4;

/// See the module documentation.
pub struct ThreadedRecorder<W: Write + Seek + Send + 'static> {
    tx: Option<mpsc::SyncSender<Batch>>,
    spare: mpsc::Receiver<Batch>,
    handle: Option<JoinHandle<Joined<W>>>,
    batch: Batch,
    batch_len: usize,
    /// (topic, type name) of each channel index, in the caller's order
    names: Vec<(String, String)>,
    table: ChannelTable,
    scratch: Vec<u8>,
    dropped: u64,
    file: String,
}

/// The writer thread's loop.
fn run<W: Write + Seek>(
    mut rec: Recorder<W>,
    rx: mpsc::Receiver<Batch>,
    spare: mpsc::SyncSender<Batch>,
    table: ChannelTable,
) -> Joined<W> {
    let mut err: Option<Error> = None;
    // the recorder's channel index for each of the caller's, once written to
    let mut known: Vec<Option<usize>> = Vec::new();
    loop {
        let mut batch = match rx.recv_timeout(Duration::from_millis(200)) {
            Ok(b) => b,
            Err(mpsc::RecvTimeoutError::Timeout) => {
                if err.is_none() {
                    err = rec.tick().err();
                }
                continue;
            }
            Err(mpsc::RecvTimeoutError::Disconnected) => break,
        };
        if err.is_none() {
            err = write_batch(&mut rec, &batch, &mut known, &table).err();
        } // else keep draining; the error is reported by finish
        batch.clear();
        let _ = spare.try_send(batch); // when the caller holds enough spares, freed
    }
    (rec, err)
}

fn write_batch<W: Write + Seek>(
    rec: &mut Recorder<W>,
    batch: &Batch,
    known: &mut Vec<Option<usize>>,
    table: &ChannelTable,
) -> Result<()> {
    let mut start = 0;
    for s in &batch.slots {
        let payload = batch.data.get(start..s.end).unwrap_or_default();
        start = s.end;
        match known.get(s.channel).copied().flatten() {
            Some(index) => {
                rec.write_serialized_on(index, s.log_time_ns, s.publish_time_ns, payload)?
            }
            None => {
                // first message of this channel: by name, which registers it (or refuses a
                // second type on a topic) at the same place in the file as a direct write
                let index = {
                    let t = table.lock().map_err(|_| Error::Thread {
                        file: rec.file().to_string(),
                        detail: "the channel table was poisoned".into(),
                    })?;
                    let d = t.get(s.channel).ok_or_else(|| Error::Thread {
                        file: rec.file().to_string(),
                        detail: format!("no channel {}", s.channel),
                    })?;
                    rec.write_serialized(
                        &d.topic,
                        &d.type_name,
                        &d.schema_text,
                        s.log_time_ns,
                        s.publish_time_ns,
                        payload,
                    )?;
                    rec.channel_index(&d.topic)
                };
                if known.len() <= s.channel {
                    known.resize(s.channel + 1, None);
                }
                known[s.channel] = index;
            }
        }
    }
    Ok(())
}

impl<W: Write + Seek + Send + 'static> ThreadedRecorder<W> {
    /// Start the writer thread. `batch_len` messages are handed over at a time (1 for the
    /// lowest delay; a few hundred for throughput), at most `queue_batches` batches wait.
    pub fn start(rec: Recorder<W>, batch_len: usize, queue_batches: usize) -> Result<Self> {
        let file = rec.file().to_string();
        let (tx, rx) = mpsc::sync_channel::<Batch>(queue_batches.max(1));
        let (spare_tx, spare) = mpsc::sync_channel::<Batch>(SPARE_BATCHES);
        let table: ChannelTable = Arc::default();
        let thread_table = Arc::clone(&table);
        let handle = std::thread::Builder::new()
            .name("evdp-recorder".into())
            .spawn(move || run(rec, rx, spare_tx, thread_table))
            .map_err(|e| Error::Io {
                file: file.clone(),
                action: "starting the recorder thread",
                source: e,
            })?;
        let batch_len = batch_len.max(1);
        Ok(ThreadedRecorder {
            tx: Some(tx),
            spare,
            handle: Some(handle),
            batch: Batch::default(),
            batch_len,
            names: Vec::new(),
            table,
            scratch: Vec::with_capacity(512),
            dropped: 0,
            file,
        })
    }

    /// Messages dropped so far: the queue was full, the writer had stopped, or (a bug in a
    /// message type) the message did not encode.
    pub fn dropped(&self) -> u64 {
        self.dropped
    }

    /// The channel index of (`topic`, `type_name`), added to the table on first use.
    fn channel(
        &mut self,
        topic: &str,
        type_name: &str,
        schema_text: impl FnOnce() -> String,
    ) -> usize {
        if let Some(i) = self
            .names
            .iter()
            .position(|(t, ty)| t == topic && ty == type_name)
        {
            return i;
        }
        let def = ChannelDef {
            topic: topic.to_string(),
            type_name: type_name.to_string(),
            schema_text: schema_text(),
        };
        // a poisoned table means the writer thread panicked: finish reports it
        if let Ok(mut t) = self.table.lock() {
            t.push(def);
        }
        self.names.push((topic.to_string(), type_name.to_string()));
        self.names.len() - 1
    }

    /// Appends a message whose payload is already at the end of the batch's buffer.
    fn add(&mut self, channel: usize, log_ns: u64, pub_ns: u64, wait: bool) {
        self.batch.slots.push(Slot {
            channel,
            log_time_ns: log_ns,
            publish_time_ns: pub_ns,
            end: self.batch.data.len(),
        });
        if self.batch.slots.len() >= self.batch_len {
            self.send_batch(wait);
        }
    }

    fn send_batch(&mut self, wait: bool) {
        if self.batch.slots.is_empty() {
            return;
        }
        let next = match self.spare.try_recv() {
            Ok(b) => b,
            Err(_) => Batch {
                slots: Vec::with_capacity(self.batch_len),
                data: Vec::with_capacity(self.batch.data.capacity()),
            },
        };
        let b = std::mem::replace(&mut self.batch, next);
        let n = b.slots.len() as u64;
        let ok = match &self.tx {
            Some(tx) if wait => tx.send(b).is_ok(),
            Some(tx) => tx.try_send(b).is_ok(),
            None => false,
        };
        if !ok {
            self.dropped += n;
        }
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
        if let Err(source) = msg.encode_into(&mut self.scratch) {
            self.dropped += 1;
            return Err(Error::Encode {
                file: self.file.clone(),
                topic: topic.to_string(),
                source,
            });
        }
        let channel = self.channel(topic, M::TYPE_NAME, M::schema_text);
        self.batch.data.extend_from_slice(&self.scratch);
        self.add(channel, log_ns, pub_ns, wait);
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
        let channel = self.channel(topic, type_name, || schema_text.to_string());
        self.batch.data.extend_from_slice(&data);
        self.add(channel, log_ns, pub_ns, true);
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

    /// Two topics interleaved, a copied payload and batches that cut through them: the file is
    /// byte for byte the direct writer's, and a second type on a topic fails as it does there.
    #[test]
    fn interleaved_topics_and_copied_payloads_match_direct_writes() {
        use crate::msgs::CanFrame;
        let frame = |k: u64| {
            CanFrame::new(
                Header::new(1_000 + k, "can"),
                0x100 + (k % 7) as u32,
                false,
                &k.to_le_bytes(),
            )
        };
        let copied = sample(99).encode().expect("encode");
        let schema = RigSample::schema_text();
        let mut direct = recorder();
        for k in 0..3000 {
            direct
                .write("/can/rx", 10 + k, 10 + k, &frame(k))
                .expect("w");
            if k % 3 == 2 {
                direct
                    .write("/evdp/rig/sample", 10 + k, 1000 + k, &sample(k))
                    .expect("w");
            }
            if k % 1000 == 0 {
                direct
                    .write_serialized(
                        "/copied",
                        "evdp_msgs/msg/RigSample",
                        &schema,
                        10 + k,
                        5,
                        &copied,
                    )
                    .expect("w");
            }
        }
        let (_, want) = direct.finish_into_inner().expect("finish");
        let mut t = ThreadedRecorder::start(recorder(), 37, 2).expect("start");
        for k in 0..3000 {
            t.push_wait("/can/rx", 10 + k, 10 + k, &frame(k))
                .expect("push");
            if k % 3 == 2 {
                t.push_wait("/evdp/rig/sample", 10 + k, 1000 + k, &sample(k))
                    .expect("push");
            }
            if k % 1000 == 0 {
                t.push_serialized_wait(
                    "/copied",
                    "evdp_msgs/msg/RigSample",
                    &schema,
                    10 + k,
                    5,
                    copied.clone(),
                );
            }
        }
        let (rec, dropped) = t.finish().expect("finish");
        assert_eq!(dropped, 0);
        let (summary, got) = rec.finish_into_inner().expect("finish");
        assert_eq!(summary.messages, 3000 + 1000 + 3);
        assert!(got.get_ref() == want.get_ref(), "files differ");

        // a second type on a topic: the writer's error, through finish
        let mut t = ThreadedRecorder::start(recorder(), 4, 2).expect("start");
        t.push_wait("/x", 1, 1, &sample(1)).expect("push");
        t.push_wait("/x", 2, 2, &frame(2)).expect("push");
        let e = t.finish().err().expect("type conflict");
        assert!(matches!(e, Error::TopicTypeConflict { .. }), "{e}");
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

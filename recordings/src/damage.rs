//! Damage as the commands report it: one entry per problem (what, where, how many messages
//! lost, a readable one-line message), the same JSON shape in every summary (`replay`,
//! `calibrate`, `report`, `recording info`).
//!
//! Kinds (`what`): `truncated` (the file ends early), `corrupt` (a damaged chunk or record,
//! skipped; reading went on), `undecodable` (messages whose payload does not decode, dropped),
//! `implausible` (samples with a value outside the physical limits of
//! [`RigSample::implausible`](crate::msgs::RigSample::implausible), dropped: a pressure of
//! 1e44 Pa is damage, not data).

use crate::reader::{Damage, DamageKind};

/// One damage of one input.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize)]
pub struct DamageEntry {
    /// The input file.
    pub file: String,
    /// `truncated`, `corrupt`, `undecodable` or `implausible`.
    pub what: String,
    /// Byte offset of the damaged record (for `truncated`: the end of the file).
    pub offset: Option<u64>,
    /// Number of the damaged chunk (0-based, file order), if the damage is in one.
    pub chunk: Option<u64>,
    /// Messages lost, when known (`null`: unknown, e.g. bytes skipped by a scan).
    pub messages_lost: Option<u64>,
    /// One readable line.
    pub message: String,
}

impl DamageEntry {
    /// The entry of a reader damage.
    pub fn from_damage(file: &str, d: &Damage) -> DamageEntry {
        DamageEntry {
            file: file.to_string(),
            what: match d.kind {
                DamageKind::Truncated => "truncated",
                DamageKind::Corrupt => "corrupt",
            }
            .into(),
            offset: Some(d.offset),
            chunk: d.chunk,
            messages_lost: d.messages_lost,
            message: format!("{file}: {d}"),
        }
    }
}

/// Collects the damage of reading one input: the reader's, and samples dropped after decoding.
#[derive(Debug, Clone, Default)]
pub struct DamageLog {
    file: String,
    reader: Vec<DamageEntry>,
    undecodable: u64,
    first_undecodable: Option<String>,
    implausible: u64,
    first_implausible: Option<String>,
}

impl DamageLog {
    pub fn new(file: impl Into<String>) -> DamageLog {
        DamageLog {
            file: file.into(),
            ..DamageLog::default()
        }
    }

    /// Takes the reader's damages (call once, at the end of the read).
    pub fn reader_damages(&mut self, damages: &[Damage]) {
        self.reader = damages
            .iter()
            .map(|d| DamageEntry::from_damage(&self.file, d))
            .collect();
    }

    /// A message whose payload did not decode (dropped).
    pub fn undecodable(&mut self, log_time_ns: u64, why: &str) {
        self.undecodable += 1;
        if self.first_undecodable.is_none() {
            self.first_undecodable = Some(format!("first at log time {log_time_ns} ns: {why}"));
        }
    }

    /// A sample with an implausible value (dropped).
    pub fn implausible(&mut self, log_time_ns: u64, why: &str) {
        self.implausible += 1;
        if self.first_implausible.is_none() {
            self.first_implausible = Some(format!("first at log time {log_time_ns} ns: {why}"));
        }
    }

    /// Whether anything was damaged or lost.
    pub fn any(&self) -> bool {
        !self.reader.is_empty() || self.undecodable > 0 || self.implausible > 0
    }

    /// Samples dropped after reading (undecodable and implausible).
    pub fn dropped(&self) -> u64 {
        self.undecodable + self.implausible
    }

    /// Every entry, reader damages first.
    pub fn entries(&self) -> Vec<DamageEntry> {
        let mut out = self.reader.clone();
        for (what, n, first) in [
            ("undecodable", self.undecodable, &self.first_undecodable),
            ("implausible", self.implausible, &self.first_implausible),
        ] {
            if n > 0 {
                out.push(DamageEntry {
                    file: self.file.clone(),
                    what: what.into(),
                    offset: None,
                    chunk: None,
                    messages_lost: Some(n),
                    message: format!(
                        "{}: {n} {what} sample{} dropped ({})",
                        self.file,
                        if n == 1 { "" } else { "s" },
                        first.as_deref().unwrap_or("")
                    ),
                });
            }
        }
        out
    }
}

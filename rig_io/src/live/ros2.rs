//! The live loop's ROS 2 end: rig samples from `/evdp/rig/sample`, the twin's prediction,
//! residual and diagnostics published on `/evdp/twin/*` ([`TwinNode`]). The latency is from
//! DDS's receive time to the publication; `samples_missing` counts DDS sequence gaps.

use super::{Ctx, Extra, Incoming, Link, LinkEvent, LinkStatus};
use crate::ros2::{Received, TwinNode};
use recordings::msgs::{Diagnostics, Residual, TwinPrediction};
use std::collections::BTreeMap;
use std::time::Duration;

/// See the [module docs](self).
pub struct Ros2Link {
    node: TwinNode,
    domain_id: u16,
    lost_seen: u64,
}

impl Ros2Link {
    /// The link over a started node on `domain_id`.
    pub fn new(node: TwinNode, domain_id: u16) -> Self {
        Ros2Link {
            node,
            domain_id,
            lost_seen: 0,
        }
    }

    pub fn node(&self) -> &TwinNode {
        &self.node
    }

    /// Tears the node down in order (idempotent).
    pub fn shutdown(&mut self) {
        self.node.shutdown();
    }

    fn incoming(&mut self, r: Received) -> LinkEvent {
        let lost = self.node.samples_lost();
        let missing_before = lost.saturating_sub(self.lost_seen);
        self.lost_seen = lost;
        LinkEvent::Sample(Incoming {
            sample: r.sample,
            rx_ns: r.receive_time_ns,
            missing_before,
            counter: 0,
        })
    }
}

impl Link for Ros2Link {
    fn name(&self) -> String {
        format!("ros2:{}", self.domain_id)
    }

    fn recv(&mut self, timeout: Duration, _cx: &mut Ctx) -> Option<LinkEvent> {
        let r = self.node.recv(timeout)?;
        Some(self.incoming(r))
    }

    fn drain(&mut self, stop_ns: u64, _cx: &mut Ctx) -> Option<LinkEvent> {
        let r = self.node.try_recv()?;
        (r.receive_time_ns <= stop_ns).then(|| self.incoming(r))
    }

    fn publish(&mut self, _inc: &Incoming, pred: &TwinPrediction, res: &Residual, _cx: &mut Ctx) {
        self.node.publish_prediction(pred.clone());
        self.node.publish_residual(res.clone());
    }

    fn publish_diagnostics(&mut self, d: &Diagnostics, _cx: &mut Ctx) {
        self.node.publish_diagnostics(d.clone());
    }

    fn status(&self) -> LinkStatus {
        LinkStatus {
            lost: self.node.samples_lost(),
            unknown_frames: 0,
            error_frames: 0,
            problems: self.node.read_errors() + self.node.publish_errors(),
            text: format!(
                "{} rig publisher(s), {} unreadable, {} publish errors",
                self.node.sample_publishers(),
                self.node.read_errors(),
                self.node.publish_errors()
            ),
        }
    }

    fn summary(&self) -> BTreeMap<&'static str, Extra> {
        BTreeMap::from([
            ("unreadable", Extra::U64(self.node.read_errors())),
            ("publish_errors", Extra::U64(self.node.publish_errors())),
            (
                "rig_publishers",
                Extra::U64(self.node.sample_publishers() as u64),
            ),
        ])
    }
}

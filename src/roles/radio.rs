//! The radio between the roles, in simulated time: every coordination message is offered to one
//! [`LinkModel`] when it is sent (its departure is its tick's time), and is handed to its
//! receiver at the first tick at or after its arrival — never, when the link lost it or the
//! channel's queue had no room. Both engines hold messages here, so a seed gives the same fates
//! on both. Ideal links never build one (the engines then pass messages on directly).
//!
//! A message sent during a tick's control step (a peer state, a position report) cannot act
//! before the next tick even over an ideal link, so it is due at the next tick at the earliest;
//! a virtual-point update is issued before the control step and may act in its own tick.
use crate::core::link::{Fate, LinkKind, LinkModel, LinksConfig, LinksSummary, Node, Offer};
use crate::roles::messages::{PeerStateMsg, VirtualPointMsg};
use rustc_hash::FxHashMap;
use std::collections::BTreeMap;
use std::mem::size_of;

/// A message on the air.
#[derive(Debug, Clone, Copy)]
enum Carried {
    Update(VirtualPointMsg),
    Peer(PeerStateMsg),
}

impl Carried {
    fn message(&self) -> RadioMessage {
        match self {
            Carried::Update(_) => RadioMessage::Update,
            Carried::Peer(_) => RadioMessage::Peer,
        }
    }
}

/// What a message on the radio carried.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RadioMessage {
    /// A virtual-point update.
    Update,
    /// A peer state (or, to the coordinator, a position report).
    Peer,
}

/// Why the radio did not hand a message on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum NotHandedOn {
    /// Lost on the air.
    Lost,
    /// No room in the channel's queue.
    QueueFull,
    /// Overtaken by a later message of its link, and refused.
    OutOfOrder,
}

/// A message the radio did not hand on (kept once [`Radio::keep_undelivered`] was called).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Undelivered {
    pub sent_tick: u64,
    pub from: Node,
    pub to: Node,
    /// The sender's sequence number.
    pub seq: u64,
    pub bytes: u32,
    pub message: RadioMessage,
    pub why: NotHandedOn,
}

#[derive(Debug, Clone, Copy)]
struct Held {
    from: Node,
    to: Node,
    /// The message's tick and sequence number: its place in its link's order.
    order: (u64, u64),
    msg: Carried,
}

/// The coordination messages on the air, and the link model that decides their fate.
#[derive(Debug, Clone)]
pub struct Radio {
    model: LinkModel,
    dt_s: f64,
    /// Updates and peer states on the air, by the tick they fall due (a tick looks at its own
    /// messages only, however many are on the air).
    updates: BTreeMap<u64, Vec<Held>>,
    peers: BTreeMap<u64, Vec<Held>>,
    /// The latest message handed on over each directed link.
    last: FxHashMap<(Node, Node), (u64, u64)>,
    /// Delivered after a later message of its link, and refused (a receiver keeps the newest).
    pub out_of_order: u64,
    /// The messages not handed on since the last [`Radio::take_undelivered`]; None: not kept.
    undelivered: Option<Vec<Undelivered>>,
}

impl Radio {
    /// The radio of `config` for a control step of `dt_s`; None when every link is ideal.
    pub fn new(config: &LinksConfig, seed: u64, dt_s: f64) -> Option<Radio> {
        (!config.is_ideal()).then(|| Radio {
            model: LinkModel::new(*config, seed),
            dt_s,
            updates: BTreeMap::new(),
            peers: BTreeMap::new(),
            last: FxHashMap::default(),
            out_of_order: 0,
            undelivered: None,
        })
    }

    /// Keeps a record of every message the radio does not hand on, for the run's message log.
    pub fn keep_undelivered(&mut self) {
        self.undelivered.get_or_insert_with(Vec::new);
    }

    /// The messages not handed on since the last call, appended to `out` (none unless
    /// [`Radio::keep_undelivered`] was called).
    pub fn take_undelivered(&mut self, out: &mut Vec<Undelivered>) {
        if let Some(kept) = self.undelivered.as_mut() {
            out.append(kept);
        }
    }

    /// A virtual-point update the coordinator issues at `tick`.
    pub fn send_update(&mut self, tick: u64, msg: VirtualPointMsg) {
        let order = (msg.header.tick, msg.header.seq);
        self.offer(
            tick,
            tick,
            Node::Coordinator,
            Node::Vehicle(msg.vehicle),
            size_of::<VirtualPointMsg>(),
            order,
            Carried::Update(msg),
        );
    }

    /// A peer state (or, to the coordinator, a position report) for receiver `to`, sent after
    /// the control step of the tick it describes.
    pub fn send_peer(&mut self, to: Node, msg: PeerStateMsg) {
        let tick = msg.header.tick;
        let order = (tick, msg.header.seq);
        self.offer(
            tick,
            tick + 1,
            Node::Vehicle(msg.from),
            to,
            size_of::<PeerStateMsg>(),
            order,
            Carried::Peer(msg),
        );
    }

    #[allow(clippy::too_many_arguments)]
    fn offer(
        &mut self,
        tick: u64,
        earliest_tick: u64,
        from: Node,
        to: Node,
        bytes: usize,
        order: (u64, u64),
        msg: Carried,
    ) {
        let sent_s = tick as f64 * self.dt_s;
        let fate = self.model.offer(&Offer {
            at_s: sent_s,
            from,
            to,
            class: LinkKind::of(from, to).name(),
            bytes: bytes as u32,
        });
        let why = match fate {
            Fate::Delivered { .. } => None,
            Fate::Lost => Some(NotHandedOn::Lost),
            Fate::QueueFull => Some(NotHandedOn::QueueFull),
        };
        if let (Some(why), Some(kept)) = (why, self.undelivered.as_mut()) {
            kept.push(Undelivered {
                sent_tick: tick,
                from,
                to,
                seq: order.1,
                bytes: bytes as u32,
                message: msg.message(),
                why,
            });
        }
        if let Fate::Delivered { at_s } = fate {
            // The first tick at or after the arrival; the tolerance keeps a zero delay in its
            // own tick despite rounding.
            let ticks_late = ((at_s - sent_s) / self.dt_s - 1e-9).ceil().max(0.0) as u64;
            let due_tick = (tick + ticks_late).max(earliest_tick);
            let on_the_air = match msg {
                Carried::Update(_) => &mut self.updates,
                Carried::Peer(_) => &mut self.peers,
            };
            on_the_air.entry(due_tick).or_default().push(Held {
                from,
                to,
                order,
                msg,
            });
        }
    }

    /// The first tick at which an update falls due (`u64::MAX`: none on the air): the
    /// coordinator must be synced then, since it is the one that hands updates on.
    pub fn next_update_due(&self) -> u64 {
        self.updates
            .first_key_value()
            .map_or(u64::MAX, |(&due, _)| due)
    }

    /// The messages of `on_the_air` due by `tick`, removed from the air in link order
    /// (receiver, sender, then the message's own order); one overtaken by a later one
    /// already handed on is refused.
    fn take(
        on_the_air: &mut BTreeMap<u64, Vec<Held>>,
        last: &mut FxHashMap<(Node, Node), (u64, u64)>,
        out_of_order: &mut u64,
        mut undelivered: Option<&mut Vec<Undelivered>>,
        tick: u64,
    ) -> Vec<Held> {
        let mut due = Vec::new();
        while let Some(entry) = on_the_air.first_entry() {
            if *entry.key() > tick {
                break;
            }
            due.append(&mut entry.remove());
        }
        // Every message of a link has its own (tick, sequence): the keys are distinct.
        due.sort_unstable_by_key(|h| (h.to, h.from, h.order));
        due.retain(|h| {
            let newest = last.entry((h.from, h.to)).or_insert((0, 0));
            if h.order < *newest {
                *out_of_order += 1;
                if let Some(kept) = undelivered.as_deref_mut() {
                    kept.push(Undelivered {
                        sent_tick: h.order.0,
                        from: h.from,
                        to: h.to,
                        seq: h.order.1,
                        bytes: match h.msg {
                            Carried::Update(_) => size_of::<VirtualPointMsg>(),
                            Carried::Peer(_) => size_of::<PeerStateMsg>(),
                        } as u32,
                        message: h.msg.message(),
                        why: NotHandedOn::OutOfOrder,
                    });
                }
                return false;
            }
            *newest = h.order;
            true
        });
        due
    }

    /// The virtual-point updates due by `tick`, appended to `out`.
    pub fn take_updates(&mut self, tick: u64, out: &mut Vec<VirtualPointMsg>) {
        let due = Radio::take(
            &mut self.updates,
            &mut self.last,
            &mut self.out_of_order,
            self.undelivered.as_mut(),
            tick,
        );
        for h in due {
            if let Carried::Update(msg) = h.msg {
                out.push(msg);
            }
        }
    }

    /// The peer states due by `tick`, with their receivers, appended to `out`.
    pub fn take_peers(&mut self, tick: u64, out: &mut Vec<(Node, PeerStateMsg)>) {
        let due = Radio::take(
            &mut self.peers,
            &mut self.last,
            &mut self.out_of_order,
            self.undelivered.as_mut(),
            tick,
        );
        for h in due {
            if let Carried::Peer(msg) = h.msg {
                out.push((h.to, msg));
            }
        }
    }

    /// Forgets the updates on the air: their sender (the coordinator) is gone, and with it
    /// the radio queue that held them.
    pub fn clear_updates(&mut self) {
        self.updates.clear();
    }

    pub fn model(&self) -> &LinkModel {
        &self.model
    }

    /// `summary.json` `links` over a run of `sim_time_s`.
    pub fn summary(&self, config: &LinksConfig, sim_time_s: f64) -> LinksSummary {
        LinksSummary::of(
            config,
            [&self.model.records()],
            self.out_of_order,
            sim_time_s,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::link::{LinkOverrides, LossModel};
    use crate::core::mission::VpLaw;
    use crate::roles::messages::{Header, COORDINATOR_ID};

    fn update(vehicle: u32, seq: u64, tick: u64) -> VirtualPointMsg {
        VirtualPointMsg::encode(
            Header::new(COORDINATOR_ID, seq, tick),
            vehicle,
            &VpLaw::Follow,
        )
    }

    fn peer(from: u32, tick: u64) -> PeerStateMsg {
        PeerStateMsg {
            header: Header::new(from, tick, tick),
            from,
            tracking: 0,
            t_s: 0.0,
            x_m: 0.0,
            y_m: 0.0,
            vx_mps: 0.0,
            vy_mps: 0.0,
            offset_x_m: 0.0,
            offset_y_m: 0.0,
        }
    }

    fn latency(ms: f64) -> LinksConfig {
        LinksConfig {
            latency_ms: Some(ms),
            ..Default::default()
        }
    }

    #[test]
    fn ideal_links_build_no_radio() {
        assert!(Radio::new(&LinksConfig::default(), 1, 1.0).is_none());
        assert!(Radio::new(&latency(1.0), 1, 1.0).is_some());
    }

    /// 250 ms at ΔT = 0.1 s: an update issued at tick 10 arrives at 1.25 s and acts at tick 13;
    /// the coordinator is told to wake then.
    #[test]
    fn an_update_is_due_at_the_first_tick_after_its_arrival() {
        let mut radio = Radio::new(&latency(250.0), 1, 0.1).unwrap();
        radio.send_update(10, update(2, 0, 10));
        assert_eq!(radio.next_update_due(), 13);
        let mut out = Vec::new();
        radio.take_updates(12, &mut out);
        assert!(out.is_empty());
        radio.take_updates(13, &mut out);
        assert_eq!(out.len(), 1);
        assert_eq!(radio.next_update_due(), u64::MAX);
        // Exactly one tick of latency: due one tick later, not two.
        let mut radio = Radio::new(&latency(100.0), 1, 0.1).unwrap();
        radio.send_update(7, update(0, 0, 7));
        assert_eq!(radio.next_update_due(), 8);
    }

    /// A peer state acts at the next tick at the earliest, as over an ideal link.
    #[test]
    fn a_peer_state_is_due_no_earlier_than_the_next_tick() {
        let mut radio = Radio::new(&latency(1.0), 1, 1.0).unwrap();
        radio.send_peer(Node::Vehicle(1), peer(3, 4));
        let mut out = Vec::new();
        radio.take_peers(4, &mut out);
        assert!(out.is_empty());
        radio.take_peers(5, &mut out);
        assert_eq!(out.len(), 1);
        assert_eq!(out[0].0, Node::Vehicle(1));
    }

    /// With heavy jitter some messages overtake others; the overtaken ones are refused and
    /// counted, and the rest come out in their link's order.
    #[test]
    fn overtaken_messages_are_refused_and_the_rest_keep_their_order() {
        let config = LinksConfig {
            latency_ms: Some(0.0),
            jitter_ms: Some(500.0),
            ..Default::default()
        };
        let mut radio = Radio::new(&config, 3, 0.1).unwrap();
        let mut handed = Vec::new();
        for tick in 0..2000 {
            radio.send_update(tick, update(0, tick, tick));
            radio.take_updates(tick, &mut handed);
        }
        radio.take_updates(u64::MAX, &mut handed);
        assert!(handed.windows(2).all(|w| w[0].header.seq < w[1].header.seq));
        assert!(radio.out_of_order > 0);
        assert_eq!(handed.len() as u64 + radio.out_of_order, 2000);
    }

    /// Kept on request: every message not handed on, with its link, sequence number and why.
    #[test]
    fn the_messages_not_handed_on_are_kept_with_their_reason() {
        let config = LinksConfig {
            latency_ms: Some(0.0),
            jitter_ms: Some(500.0),
            downlink: LinkOverrides {
                loss: Some(LossModel::Bernoulli { p: 0.2 }),
                ..Default::default()
            },
            ..Default::default()
        };
        let mut radio = Radio::new(&config, 5, 0.1).unwrap();
        radio.keep_undelivered();
        let (mut handed, mut kept) = (Vec::new(), Vec::new());
        for tick in 0..500 {
            radio.send_update(tick, update(3, tick, tick));
            radio.take_updates(tick, &mut handed);
            radio.take_undelivered(&mut kept);
        }
        radio.take_updates(u64::MAX, &mut handed);
        radio.take_undelivered(&mut kept);
        let count = |why| kept.iter().filter(|u| u.why == why).count() as u64;
        let lost = radio.summary(&config, 50.0).classes["downlink"].counts.lost;
        assert!(lost > 0 && radio.out_of_order > 0);
        assert_eq!(count(NotHandedOn::Lost), lost);
        assert_eq!(count(NotHandedOn::OutOfOrder), radio.out_of_order);
        assert_eq!(handed.len() + kept.len(), 500);
        assert!(kept.iter().all(|u| u.from == Node::Coordinator
            && u.to == Node::Vehicle(3)
            && u.seq == u.sent_tick
            && u.message == RadioMessage::Update
            && u.bytes as usize == size_of::<VirtualPointMsg>()));
    }

    #[test]
    fn lost_messages_never_arrive_and_are_counted_by_kind() {
        let config = LinksConfig {
            downlink: LinkOverrides {
                loss: Some(LossModel::Bernoulli { p: 1.0 }),
                ..Default::default()
            },
            ..Default::default()
        };
        let mut radio = Radio::new(&config, 1, 1.0).unwrap();
        radio.send_update(0, update(1, 0, 0));
        radio.send_peer(Node::Coordinator, peer(1, 0));
        let (mut updates, mut peers) = (Vec::new(), Vec::new());
        radio.take_updates(100, &mut updates);
        radio.take_peers(100, &mut peers);
        assert!(updates.is_empty());
        assert_eq!(peers.len(), 1);
        let s = radio.summary(&config, 10.0);
        assert_eq!(s.classes["downlink"].counts.lost, 1);
        assert_eq!(s.classes["uplink"].counts.delivered, 1);
        assert_eq!(s.preset, "ideal");
    }
}

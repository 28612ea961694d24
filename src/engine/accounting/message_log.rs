//! Every coordination message of a run, one record each: when it was sent and delivered (in
//! simulated ticks), who sent it to whom, its size, its measured wall-clock latency where a
//! transport measured one, and its fate. The run directory's `messages.csv` is this log
//! ([`write_csv`], [`parse_csv_line`]); `summary.json`'s `messages` counts the same traffic.
//!
//! Only the coordination class is logged: sensor and actuator traffic is the wiring inside an
//! aircraft (one message each way per vehicle per tick) and the clock is the simulator's own.
use crate::core::link::Node;
use crate::roles::messages::{Header, PeerStateMsg, VirtualPointMsg};
use crate::roles::radio::{NotHandedOn, RadioMessage, Undelivered};
use serde::{Deserialize, Serialize};
use std::io::{self, Write};
use std::mem::size_of;

/// Rows a run keeps by default (`output.messages_max_rows`): the paper scenario needs 18 with
/// loose coupling and about 13,500 with consensus; a million rows is about 75 MB of CSV.
pub const DEFAULT_MAX_ROWS: u64 = 1_000_000;

/// The header of `messages.csv`.
pub const MESSAGES_HEADER: &str =
    "sent_s,delivered_s,latency_s,class,kind,sender,receiver,seq,bytes,wall_latency_ns,fate";

/// What a coordination message carries.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum MessageKind {
    /// A virtual-point update (coordinator → vehicle): the law its virtual point follows.
    VirtualPoint,
    /// A vehicle's own state, to a neighbour or (tight structure) to the coordinator.
    PeerState,
}

impl MessageKind {
    pub fn name(self) -> &'static str {
        match self {
            MessageKind::VirtualPoint => "virtual_point",
            MessageKind::PeerState => "peer_state",
        }
    }

    fn parse(text: &str) -> Option<MessageKind> {
        [MessageKind::VirtualPoint, MessageKind::PeerState]
            .into_iter()
            .find(|k| k.name() == text)
    }
}

/// What became of a message.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum MessageFate {
    /// Handed to its receiver's role.
    Delivered,
    /// Transmitted and lost on the air (the radio's loss model).
    Lost,
    /// Dropped for want of room in the radio channel's queue.
    QueueFull,
    /// Arrived after a later message of its link and refused (a receiver keeps the newest).
    OutOfOrder,
}

impl MessageFate {
    pub const ALL: [MessageFate; 4] = [
        MessageFate::Delivered,
        MessageFate::Lost,
        MessageFate::QueueFull,
        MessageFate::OutOfOrder,
    ];

    pub fn name(self) -> &'static str {
        match self {
            MessageFate::Delivered => "delivered",
            MessageFate::Lost => "lost",
            MessageFate::QueueFull => "queue_full",
            MessageFate::OutOfOrder => "out_of_order",
        }
    }
}

/// One coordination message.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct MessageRecord {
    /// The tick it was sent at (its header's tick).
    pub sent_tick: u64,
    /// The tick its receiver's role applied it; None when it was not delivered.
    pub delivered_tick: Option<u64>,
    pub kind: MessageKind,
    pub sender: Node,
    pub receiver: Node,
    /// The sender's sequence number on that channel (the header's `seq`).
    pub seq: u64,
    /// Payload bytes (the message's in-memory size, as the ledger counts it).
    pub bytes: u32,
    /// From the send stamp in its header to the moment the receiver's role applied it,
    /// CLOCK_MONOTONIC ns (engines with a transport only).
    pub wall_latency_ns: Option<u64>,
    pub fate: MessageFate,
}

impl MessageRecord {
    /// The tick the record belongs to in time order: its delivery, or its sending when it was
    /// never delivered.
    pub fn event_tick(&self) -> u64 {
        self.delivered_tick.unwrap_or(self.sent_tick)
    }

    /// The order of messages.csv, the same for every engine: time, then receiver, sender, kind
    /// and sequence number (every message of a link has its own).
    fn order_key(&self) -> (u64, Node, Node, MessageKind, u64, u64, MessageFate) {
        (
            self.event_tick(),
            self.receiver,
            self.sender,
            self.kind,
            self.sent_tick,
            self.seq,
            self.fate,
        )
    }
}

/// The records of one process (or one in-process run), at most `max_rows` of them: the ones
/// past that are counted in `left_out`, not kept.
/// A coordination message handed to its receiver's role: what its row of messages.csv says.
pub struct Delivery<'a> {
    pub kind: MessageKind,
    pub sender: Node,
    pub receiver: Node,
    pub header: &'a Header,
    pub bytes: usize,
    /// The tick it was handed on at.
    pub tick: u64,
    /// CLOCK_MONOTONIC when a transport applied it (none in process: no wall-clock latency).
    pub applied_ns: Option<u64>,
}

impl<'a> Delivery<'a> {
    /// A virtual-point update that reached its vehicle's role at `tick`.
    pub fn update(msg: &'a VirtualPointMsg, tick: u64) -> Delivery<'a> {
        Delivery {
            kind: MessageKind::VirtualPoint,
            sender: Node::Coordinator,
            receiver: Node::Vehicle(msg.vehicle),
            header: &msg.header,
            bytes: size_of::<VirtualPointMsg>(),
            tick,
            applied_ns: None,
        }
    }

    /// A peer state that reached `to` at `tick`.
    pub fn peer(msg: &'a PeerStateMsg, to: Node, tick: u64) -> Delivery<'a> {
        Delivery {
            kind: MessageKind::PeerState,
            sender: Node::Vehicle(msg.from),
            receiver: to,
            header: &msg.header,
            bytes: size_of::<PeerStateMsg>(),
            tick,
            applied_ns: None,
        }
    }

    /// The same delivery, applied at `now_ns` (CLOCK_MONOTONIC) by a transport.
    pub fn applied_at(self, now_ns: u64) -> Delivery<'a> {
        Delivery {
            applied_ns: Some(now_ns),
            ..self
        }
    }
}

/// Records a delivery in `log` when there is one, with its wall-clock latency from the
/// header's send stamp when a transport applied it.
#[inline]
pub fn log_delivery(log: &mut Option<MessageLog>, d: Delivery) {
    if let Some(log) = log.as_mut() {
        log.push(MessageRecord {
            sent_tick: d.header.tick,
            delivered_tick: Some(d.tick),
            kind: d.kind,
            sender: d.sender,
            receiver: d.receiver,
            seq: d.header.seq,
            bytes: d.bytes as u32,
            wall_latency_ns: d
                .applied_ns
                .filter(|_| d.header.send_ns > 0)
                .map(|now| now.saturating_sub(d.header.send_ns)),
            fate: MessageFate::Delivered,
        });
    }
}

#[derive(Debug, Clone, Default, PartialEq)]
pub struct MessageLog {
    records: Vec<MessageRecord>,
    max_rows: u64,
    /// Records past `max_rows`, counted and not kept.
    pub left_out: u64,
}

impl MessageLog {
    /// A log that keeps at most `max_rows` records.
    pub fn new(max_rows: u64) -> MessageLog {
        MessageLog {
            records: Vec::new(),
            max_rows,
            left_out: 0,
        }
    }

    #[inline]
    pub fn push(&mut self, record: MessageRecord) {
        if (self.records.len() as u64) < self.max_rows {
            self.records.push(record);
        } else {
            self.left_out += 1;
        }
    }

    pub fn records(&self) -> &[MessageRecord] {
        &self.records
    }

    /// Adds `other`'s records (another process's), keeping at most `max_rows` in order.
    pub fn merge(&mut self, other: MessageLog) {
        self.left_out += other.left_out;
        self.records.extend(other.records);
        self.sort();
        let max = self.max_rows as usize;
        if self.records.len() > max {
            self.left_out += (self.records.len() - max) as u64;
            self.records.truncate(max);
        }
    }

    /// Puts the records in messages.csv's order.
    pub fn sort(&mut self) {
        self.records.sort_unstable_by_key(MessageRecord::order_key);
    }

    /// What summary.json says about the log.
    pub fn summary(&self) -> MessageLogSummary {
        MessageLogSummary {
            rows: self.records.len() as u64,
            left_out: self.left_out,
        }
    }
}

/// `summary.json` `message_log`: how many rows messages.csv holds, and how many it left out
/// (past `output.messages_max_rows`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct MessageLogSummary {
    pub rows: u64,
    pub left_out: u64,
}

/// The record of a message the radio did not hand on.
pub fn undelivered_record(u: &Undelivered) -> MessageRecord {
    MessageRecord {
        sent_tick: u.sent_tick,
        delivered_tick: None,
        kind: match u.message {
            RadioMessage::Update => MessageKind::VirtualPoint,
            RadioMessage::Peer => MessageKind::PeerState,
        },
        sender: u.from,
        receiver: u.to,
        seq: u.seq,
        bytes: u.bytes,
        wall_latency_ns: None,
        fate: match u.why {
            NotHandedOn::Lost => MessageFate::Lost,
            NotHandedOn::QueueFull => MessageFate::QueueFull,
            NotHandedOn::OutOfOrder => MessageFate::OutOfOrder,
        },
    }
}

/// `coordinator` or `vehicle_N`.
pub fn node_name(node: Node) -> String {
    match node {
        Node::Coordinator => "coordinator".to_string(),
        Node::Vehicle(i) => format!("vehicle_{i}"),
    }
}

fn parse_node(text: &str) -> Option<Node> {
    if text == "coordinator" {
        return Some(Node::Coordinator);
    }
    text.strip_prefix("vehicle_")?
        .parse()
        .ok()
        .map(Node::Vehicle)
}

/// Simulated time of `tick`, rounded to the microsecond (written in its shortest form).
pub fn tick_seconds(tick: u64, dt_s: f64) -> f64 {
    (tick as f64 * dt_s * 1e6).round() / 1e6
}

/// Writes `records` as messages.csv (header first), ticks as seconds of a `dt_s` step.
pub fn write_csv(out: &mut impl Write, records: &[MessageRecord], dt_s: f64) -> io::Result<()> {
    writeln!(out, "{MESSAGES_HEADER}")?;
    let mut line = String::with_capacity(128);
    for r in records {
        use std::fmt::Write as _;
        line.clear();
        let _ = write!(line, "{},", tick_seconds(r.sent_tick, dt_s));
        if let Some(d) = r.delivered_tick {
            let latency = tick_seconds(d.saturating_sub(r.sent_tick), dt_s);
            let _ = write!(line, "{},{latency}", tick_seconds(d, dt_s));
        } else {
            line.push(',');
        }
        let _ = write!(
            line,
            ",coordination,{},{},{},{},{},",
            r.kind.name(),
            node_name(r.sender),
            node_name(r.receiver),
            r.seq,
            r.bytes
        );
        if let Some(ns) = r.wall_latency_ns {
            let _ = write!(line, "{ns}");
        }
        let _ = writeln!(line, ",{}", r.fate.name());
        out.write_all(line.as_bytes())?;
    }
    Ok(())
}

/// Why a line of messages.csv could not be read: the column and its text.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("column {column} holds {value:?}, which is not {expected}")]
pub struct BadMessageRow {
    pub column: &'static str,
    pub value: String,
    pub expected: &'static str,
}

/// One data line of messages.csv (in [`MESSAGES_HEADER`]'s column order), ticks recovered from
/// the seconds of a `dt_s` step.
pub fn parse_csv_line(line: &str, dt_s: f64) -> Result<MessageRecord, BadMessageRow> {
    let cells: Vec<&str> = line.trim_end().split(',').collect();
    let columns: Vec<&'static str> = MESSAGES_HEADER.split(',').collect();
    let cell = |i: usize| cells.get(i).copied().unwrap_or("");
    let bad = |i: usize, expected: &'static str| BadMessageRow {
        column: columns[i],
        value: cell(i).to_string(),
        expected,
    };
    let tick = |i: usize| -> Result<u64, BadMessageRow> {
        let s: f64 = cell(i).parse().map_err(|_| bad(i, "a time in seconds"))?;
        Ok((s / dt_s).round().max(0.0) as u64)
    };
    let optional = |i: usize| !cell(i).is_empty();
    Ok(MessageRecord {
        sent_tick: tick(0)?,
        delivered_tick: if optional(1) { Some(tick(1)?) } else { None },
        kind: MessageKind::parse(cell(4)).ok_or_else(|| bad(4, "virtual_point or peer_state"))?,
        sender: parse_node(cell(5)).ok_or_else(|| bad(5, "coordinator or vehicle_N"))?,
        receiver: parse_node(cell(6)).ok_or_else(|| bad(6, "coordinator or vehicle_N"))?,
        seq: cell(7).parse().map_err(|_| bad(7, "a sequence number"))?,
        bytes: cell(8).parse().map_err(|_| bad(8, "a byte count"))?,
        wall_latency_ns: if optional(9) {
            Some(cell(9).parse().map_err(|_| bad(9, "nanoseconds"))?)
        } else {
            None
        },
        fate: MessageFate::ALL
            .into_iter()
            .find(|f| f.name() == cell(10))
            .ok_or_else(|| bad(10, "delivered, lost, queue_full or out_of_order"))?,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn record(sent: u64, delivered: Option<u64>, to: u32, seq: u64) -> MessageRecord {
        MessageRecord {
            sent_tick: sent,
            delivered_tick: delivered,
            kind: MessageKind::VirtualPoint,
            sender: Node::Coordinator,
            receiver: Node::Vehicle(to),
            seq,
            bytes: 96,
            wall_latency_ns: delivered.map(|_| 1234),
            fate: if delivered.is_some() {
                MessageFate::Delivered
            } else {
                MessageFate::Lost
            },
        }
    }

    #[test]
    fn a_record_written_as_csv_reads_back_the_same() {
        let records = [
            record(3, Some(5), 2, 7),
            record(2000, None, 0, 8),
            MessageRecord {
                kind: MessageKind::PeerState,
                sender: Node::Vehicle(4),
                receiver: Node::Coordinator,
                wall_latency_ns: None,
                ..record(7, Some(8), 0, 1)
            },
        ];
        let mut out = Vec::new();
        write_csv(&mut out, &records, 0.1).unwrap();
        let text = String::from_utf8(out).unwrap();
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines[0], MESSAGES_HEADER);
        assert_eq!(
            lines[1],
            "0.3,0.5,0.2,coordination,virtual_point,coordinator,vehicle_2,7,96,1234,delivered"
        );
        assert_eq!(
            lines[2],
            "200,,,coordination,virtual_point,coordinator,vehicle_0,8,96,,lost"
        );
        for (line, r) in lines[1..].iter().zip(&records) {
            assert_eq!(parse_csv_line(line, 0.1).unwrap(), *r);
        }
        let bad = parse_csv_line(
            "0.3,0.5,0.2,coordination,virtual_point,plant,vehicle_2,7,96,,delivered",
            0.1,
        )
        .unwrap_err();
        assert_eq!(bad.column, "sender");
        assert!(bad.to_string().contains("\"plant\""), "{bad}");
    }

    #[test]
    fn a_log_keeps_its_first_rows_and_counts_the_rest_also_when_merged() {
        let mut a = MessageLog::new(3);
        for seq in 0..5 {
            a.push(record(seq, Some(seq), 0, seq));
        }
        assert_eq!(a.records().len(), 3);
        assert_eq!(a.left_out, 2);
        let mut b = MessageLog::new(3);
        b.push(record(0, Some(0), 1, 0));
        a.merge(b);
        assert_eq!(
            a.summary(),
            MessageLogSummary {
                rows: 3,
                left_out: 3
            }
        );
        // In time order, then receiver: vehicle 0's tick-0 record before vehicle 1's.
        let kept: Vec<(u64, Node)> = a
            .records()
            .iter()
            .map(|r| (r.sent_tick, r.receiver))
            .collect();
        assert_eq!(
            kept,
            vec![
                (0, Node::Vehicle(0)),
                (0, Node::Vehicle(1)),
                (1, Node::Vehicle(0))
            ]
        );
    }
}

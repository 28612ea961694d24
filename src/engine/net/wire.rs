//! The cross-host wire format: a fixed frame header, then the role's message, every field in
//! declaration order, integers and floats little-endian at their full width (bincode's
//! fixed-int little-endian encoding, spelt out in [`WIRE`]). No field is ever skipped or
//! varint-packed, so a message type always encodes to the same length, and a frame whose length
//! or format does not match is refused before any field is used.
//!
//! ```text
//! offset  size  field
//!      0     4  magic "UAVB" (0x42564155 little-endian)
//!      4     4  format (FORMAT_VERSION)
//!      8     4  sender pid (on the sender's host)
//!     12     4  payload length in bytes
//!     16     8  sender created, CLOCK_MONOTONIC ns on the sender's host
//!     24     8  sequence number per sender, from 0
//!     32     8  sent at, CLOCK_MONOTONIC ns on the sender's host
//!     40     8  the sender's simulated link delay, ns (0: none; see below)
//!     48     -  the message (its own versioned Header first)
//! ```
//!
//! The message keeps its versioned [`Header`](crate::roles::messages::Header); the role's inbox
//! checks it after the transport hands the message on, exactly as for a local message.
//!
//! The sender's simulated delay is the one-way delay its own link adds where no kernel adds it
//! (test hosts on a kernel without netem): the receiver holds the message until `sent at` +
//! the sender's delay + its own, the path's delay (`docs/testbed.md`). A message thus carries
//! what the receiver needs, whichever host sent it.
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};

/// "UAVB" read as a little-endian u32: a frame from anything else is refused at once.
pub const FRAME_MAGIC: u32 = u32::from_le_bytes(*b"UAVB");
/// Bumped whenever the frame layout changes; receivers refuse other formats.
pub const FORMAT_VERSION: u32 = 2;
/// Bytes of the frame header.
pub const FRAME_HEADER_LEN: usize = 48;

/// The encoding of every field: little-endian, fixed width.
pub const WIRE: bincode::config::Configuration<
    bincode::config::LittleEndian,
    bincode::config::Fixint,
> = bincode::config::standard()
    .with_little_endian()
    .with_fixed_int_encoding();

/// A message that can cross hosts: every role message qualifies (plain numbers only).
pub trait Portable: Serialize + DeserializeOwned + Copy + std::fmt::Debug + 'static {}
impl<T: Serialize + DeserializeOwned + Copy + std::fmt::Debug + 'static> Portable for T {}

/// What the transport puts in front of every message.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct FrameHeader {
    pub magic: u32,
    pub format: u32,
    pub sender_pid: u32,
    pub payload_len: u32,
    pub sender_created_ns: u64,
    pub seq: u64,
    pub sent_at_ns: u64,
    /// The one-way delay the sender's link adds, simulated at the receiver; 0 on real links.
    pub sender_delay_ns: u64,
}

/// Why a received frame was refused (the reason names count in the receiver's rejections).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FrameFault {
    /// Shorter than a frame header.
    Truncated,
    /// Not a uavbs frame.
    Magic,
    /// A frame format this build does not speak.
    Format,
    /// The payload length field, the bytes present and the message type disagree.
    Length,
    /// The payload did not decode as the channel's message type.
    Payload,
}

impl FrameFault {
    /// The name it is counted under.
    pub fn reason(self) -> &'static str {
        match self {
            FrameFault::Truncated => "frame_truncated",
            FrameFault::Magic => "frame_magic",
            FrameFault::Format => "frame_format",
            FrameFault::Length => "frame_length",
            FrameFault::Payload => "frame_payload",
        }
    }
}

/// Appends the frame of `value` to `out` (cleared first); returns its length.
pub fn encode_frame<T: Portable>(header: FrameHeader, value: &T, out: &mut Vec<u8>) -> usize {
    out.clear();
    // Writing into a Vec cannot fail, and plain numbers always serialise.
    bincode::serde::encode_into_std_write(header, out, WIRE).expect("frame header encodes");
    let payload_at = out.len();
    bincode::serde::encode_into_std_write(value, out, WIRE).expect("message encodes");
    let payload_len = (out.len() - payload_at) as u32;
    out[12..16].copy_from_slice(&payload_len.to_le_bytes());
    out.len()
}

/// The header and message of one received frame, or why it is refused.
pub fn decode_frame<T: Portable>(bytes: &[u8]) -> Result<(FrameHeader, T), FrameFault> {
    if bytes.len() < FRAME_HEADER_LEN {
        return Err(FrameFault::Truncated);
    }
    let (header, used): (FrameHeader, usize) =
        bincode::serde::decode_from_slice(&bytes[..FRAME_HEADER_LEN], WIRE)
            .map_err(|_| FrameFault::Truncated)?;
    debug_assert_eq!(used, FRAME_HEADER_LEN);
    if header.magic != FRAME_MAGIC {
        return Err(FrameFault::Magic);
    }
    if header.format != FORMAT_VERSION {
        return Err(FrameFault::Format);
    }
    let payload = &bytes[FRAME_HEADER_LEN..];
    if header.payload_len as usize != payload.len() {
        return Err(FrameFault::Length);
    }
    let (value, used): (T, usize) =
        bincode::serde::decode_from_slice(payload, WIRE).map_err(|_| FrameFault::Payload)?;
    if used != payload.len() {
        return Err(FrameFault::Length);
    }
    Ok((header, value))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::geometry::{vec2, Turn};
    use crate::core::mission::VpLaw;
    use crate::roles::messages::{
        ClockAckMsg, ClockMsg, Header, VirtualPointMsg, COORDINATOR_ID, PLANT_ID,
    };

    fn header() -> FrameHeader {
        FrameHeader {
            magic: FRAME_MAGIC,
            format: FORMAT_VERSION,
            sender_pid: 4242,
            payload_len: 0,
            sender_created_ns: 7,
            seq: 3,
            sent_at_ns: 99,
            sender_delay_ns: 25_000_000,
        }
    }

    fn update() -> VirtualPointMsg {
        let law = VpLaw::GoTo {
            from: vec2(-5.0, 3.0),
            centre: vec2(1.0, 2.0),
            radius_m: 400.0,
            turn: Turn::Cw,
        };
        VirtualPointMsg::encode(Header::new(COORDINATOR_ID, 5, 120), 3, &law)
    }

    #[test]
    fn messages_encode_at_their_field_widths_little_endian() {
        let mut out = Vec::new();
        let clock = ClockMsg {
            header: Header::new(PLANT_ID, 1, 0x0102_0304_0506_0708),
            t_s: 1.5,
            flags: 1,
        };
        let len = encode_frame(header(), &clock, &mut out);
        // 5 header fields (4+4+8+8+8) + t_s (8) + flags (8): the in-memory size, no padding.
        assert_eq!(len, FRAME_HEADER_LEN + 48);
        assert_eq!(std::mem::size_of::<ClockMsg>(), 48);
        assert_eq!(&out[0..4], b"UAVB");
        assert_eq!(&out[4..8], &FORMAT_VERSION.to_le_bytes());
        assert_eq!(&out[8..12], &4242u32.to_le_bytes());
        assert_eq!(&out[12..16], &48u32.to_le_bytes());
        assert_eq!(&out[24..32], &3u64.to_le_bytes());
        assert_eq!(&out[40..48], &25_000_000u64.to_le_bytes());
        let msg = &out[FRAME_HEADER_LEN..];
        assert_eq!(&msg[0..4], &1u32.to_le_bytes(), "protocol version first");
        assert_eq!(&msg[4..8], &PLANT_ID.to_le_bytes());
        assert_eq!(&msg[16..24], &0x0102_0304_0506_0708u64.to_le_bytes());
        assert_eq!(&msg[32..40], &1.5f64.to_le_bytes());
        let (back_header, back): (FrameHeader, ClockMsg) = decode_frame(&out).unwrap();
        assert_eq!(back, clock);
        assert_eq!(back_header.payload_len, 48);
    }

    #[test]
    fn every_message_round_trips_at_its_in_memory_size() {
        let mut out = Vec::new();
        let vp = update();
        let len = encode_frame(header(), &vp, &mut out);
        assert_eq!(
            len - FRAME_HEADER_LEN,
            std::mem::size_of::<VirtualPointMsg>()
        );
        assert_eq!(decode_frame::<VirtualPointMsg>(&out).unwrap().1, vp);
        let ack = ClockAckMsg {
            header: Header::new(COORDINATOR_ID, 2, 9),
            updates_sent: 6,
            _reserved: 0,
            next_tick: u64::MAX,
        };
        let len = encode_frame(header(), &ack, &mut out);
        assert_eq!(len - FRAME_HEADER_LEN, std::mem::size_of::<ClockAckMsg>());
        assert_eq!(decode_frame::<ClockAckMsg>(&out).unwrap().1, ack);
    }

    #[test]
    fn malformed_frames_are_refused_with_their_reason() {
        let mut good = Vec::new();
        encode_frame(header(), &update(), &mut good);
        assert_eq!(
            decode_frame::<VirtualPointMsg>(&good[..20]).unwrap_err(),
            FrameFault::Truncated
        );
        let mut bad = good.clone();
        bad[0] = b'X';
        assert_eq!(
            decode_frame::<VirtualPointMsg>(&bad).unwrap_err(),
            FrameFault::Magic
        );
        let mut bad = good.clone();
        bad[4] = 99;
        assert_eq!(
            decode_frame::<VirtualPointMsg>(&bad).unwrap_err(),
            FrameFault::Format
        );
        assert_eq!(
            decode_frame::<VirtualPointMsg>(&good[..good.len() - 1]).unwrap_err(),
            FrameFault::Length
        );
        let mut longer = good.clone();
        longer.push(0);
        assert_eq!(
            decode_frame::<VirtualPointMsg>(&longer).unwrap_err(),
            FrameFault::Length
        );
        // A clock frame on an update channel: its length field is right, its type is not.
        let clock = ClockMsg {
            header: Header::new(PLANT_ID, 0, 0),
            t_s: 0.0,
            flags: 0,
        };
        let mut other = Vec::new();
        encode_frame(header(), &clock, &mut other);
        assert!(decode_frame::<VirtualPointMsg>(&other).is_err());
    }
}

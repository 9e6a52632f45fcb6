//! Streaming decoder for the data port: feed it bytes as the UART delivers them, pull frames.
//!
//! ```
//! use awr1843::{DecoderConfig, Frame, FrameDecoder, Point, SideInfo};
//!
//! let frame = Frame::from_detections(1, &[Point { x_m: 0.1, y_m: 2.0, z_m: 0.0, doppler_mps: 0.0 }],
//!     &[SideInfo { snr_centi_db: 150, noise_centi_db: 600 }]);
//! let mut stream = vec![0xAB; 13]; // garbage before the first magic word
//! stream.extend(frame.to_bytes());
//!
//! let mut decoder = FrameDecoder::new(DecoderConfig::default());
//! let mut points = 0;
//! decoder.decode_all(&stream, |result| {
//!     if let Ok(frame) = result {
//!         points += frame.detections().count();
//!     }
//! });
//! assert_eq!(points, 1);
//! assert_eq!(decoder.stats().bytes_skipped, 13);
//! ```
//!
//! Behaviour (spec section 3): sync on the magic word; validate the header ([`HeaderRepr::parse`]); wait
//! for `totalPacketLen` bytes; if another magic word shows up inside the claimed packet, the packet was cut
//! (a dropped UART chunk) and is rejected, and decoding resumes at that magic word; walk the TLVs
//! (lengths must fit and match their types); skip the padding by length. After any rejected header the
//! decoder resynchronises on the next magic word. The buffer never holds more than
//! `max_packet_len` bytes, and accepted frames are borrowed from it: no allocation per frame.

use crate::frame::{FrameView, TlvSpan, walk_tlvs};
use crate::wire::{self, Header, HeaderRepr, MAGIC, WireError, field, find_magic};

/// Decoder settings.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct DecoderConfig {
    /// Largest accepted `totalPacketLen`, bytes. Also the decoder's memory bound. Rounded up to a
    /// multiple of 32, at least 64.
    pub max_packet_len: usize,
}

/// Default packet bound: 64 KiB (a 512-bin × 32-Doppler range-Doppler heat map is 32 KiB).
pub const DEFAULT_MAX_PACKET_LEN: usize = 64 * 1024;

impl Default for DecoderConfig {
    fn default() -> Self {
        DecoderConfig {
            max_packet_len: DEFAULT_MAX_PACKET_LEN,
        }
    }
}

/// Why a packet was rejected.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum DecodeError {
    /// The header or a TLV is invalid.
    #[error("frame at stream offset {offset}: {error}")]
    Wire {
        /// Stream offset of the magic word.
        offset: u64,
        /// What was wrong.
        error: WireError,
    },
    /// Another magic word appeared inside the packet: bytes were lost and the packet is incomplete.
    #[error("frame at stream offset {offset}: cut after {got} of {expected} bytes by the next magic word")]
    Cut {
        /// Stream offset of the magic word.
        offset: u64,
        /// The packet's `totalPacketLen`.
        expected: u32,
        /// Bytes before the next magic word.
        got: usize,
    },
}

/// Rejected packets by reason.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct RejectCounts {
    /// SDK 1.x/2.x packets.
    pub legacy_sdk: u64,
    /// People-counting / tracker lab packets.
    pub people_counting: u64,
    /// SDK major version above 3.
    pub version: u64,
    /// Unknown platform.
    pub platform: u64,
    /// Bad `totalPacketLen`.
    pub packet_length: u64,
    /// More than 10 TLVs.
    pub num_tlvs: u64,
    /// A TLV that overruns the packet or has a length wrong for its type.
    pub tlv: u64,
    /// Padding inconsistent with `totalPacketLen`.
    pub padding: u64,
    /// Packets cut short by the next magic word.
    pub cut: u64,
    /// A packet still incomplete when [`FrameDecoder::finish`] was called (the capture ended).
    pub truncated_at_end: u64,
}

impl RejectCounts {
    /// Sum over all reasons.
    pub fn total(&self) -> u64 {
        self.legacy_sdk
            + self.people_counting
            + self.version
            + self.platform
            + self.packet_length
            + self.num_tlvs
            + self.tlv
            + self.padding
            + self.cut
            + self.truncated_at_end
    }
}

/// What the decoder has seen and dropped.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct DecoderStats {
    /// Bytes received.
    pub bytes_in: u64,
    /// Bytes not part of any accepted frame (garbage, partial and rejected packets).
    pub bytes_skipped: u64,
    /// Frames accepted.
    pub frames_accepted: u64,
    /// Packets rejected, by reason.
    pub frames_rejected: RejectCounts,
    /// Number of jumps in `frameNumber` between consecutive accepted frames.
    pub frame_gaps: u64,
    /// Frames missing in those jumps (sum of `new - last - 1`).
    pub frames_missing: u64,
}

/// The streaming decoder. See the module docs.
#[derive(Debug)]
pub struct FrameDecoder {
    config: DecoderConfig,
    buf: Vec<u8>,
    /// Start of unprocessed bytes in `buf`.
    start: usize,
    /// Bytes of the frame returned last, consumed on the next call.
    consume: usize,
    /// Position (absolute in `buf`) from which to keep searching for a magic word inside a pending packet.
    scan_from: usize,
    /// Stream offset of `buf[0]`.
    base_offset: u64,
    last_frame_number: Option<u32>,
    stats: DecoderStats,
}

impl FrameDecoder {
    /// A decoder with the given settings.
    pub fn new(config: DecoderConfig) -> FrameDecoder {
        let max = wire::PACKET_ALIGN * config.max_packet_len.div_ceil(wire::PACKET_ALIGN).max(2);
        let config = DecoderConfig { max_packet_len: max };
        FrameDecoder {
            config,
            buf: Vec::with_capacity(max),
            start: 0,
            consume: 0,
            scan_from: 0,
            base_offset: 0,
            last_frame_number: None,
            stats: DecoderStats::default(),
        }
    }

    /// The effective settings.
    pub fn config(&self) -> DecoderConfig {
        self.config
    }

    /// Counters so far.
    pub fn stats(&self) -> &DecoderStats {
        &self.stats
    }

    /// Bytes buffered and not yet decoded.
    pub fn pending_bytes(&self) -> usize {
        self.buf.len().saturating_sub(self.start + self.consume)
    }

    /// Appends bytes; returns how many were taken (fewer than `data.len()` only when the buffer is full:
    /// pull frames with [`FrameDecoder::next_frame`], then push the rest).
    pub fn push(&mut self, data: &[u8]) -> usize {
        self.release();
        if self.start > 0 {
            self.buf.copy_within(self.start.., 0);
            self.buf.truncate(self.buf.len() - self.start);
            self.base_offset += self.start as u64;
            self.scan_from = self.scan_from.saturating_sub(self.start);
            self.start = 0;
        }
        let room = self.config.max_packet_len.saturating_sub(self.buf.len());
        let n = room.min(data.len());
        self.buf.extend_from_slice(data.get(..n).unwrap_or(&[]));
        self.stats.bytes_in += n as u64;
        n
    }

    fn release(&mut self) {
        self.start += std::mem::take(&mut self.consume);
    }

    fn skip(&mut self, n: usize) {
        self.start += n;
        self.stats.bytes_skipped += n as u64;
    }

    fn reject(&mut self, offset: u64, error: WireError) -> DecodeError {
        let r = &mut self.stats.frames_rejected;
        match error {
            WireError::LegacySdk { .. } => r.legacy_sdk += 1,
            WireError::PeopleCounting { .. } => r.people_counting += 1,
            WireError::UnsupportedVersion { .. } => r.version += 1,
            WireError::Platform { .. } => r.platform += 1,
            WireError::PacketLength { .. } => r.packet_length += 1,
            WireError::NumTlvs { .. } => r.num_tlvs += 1,
            WireError::TlvOverrun { .. } | WireError::TlvLength { .. } => r.tlv += 1,
            WireError::Padding { .. } => r.padding += 1,
            WireError::Truncated { .. } | WireError::Magic => r.cut += 1,
        }
        // The magic word cannot overlap itself, so the next one starts at least 8 bytes on.
        self.skip(MAGIC.len());
        DecodeError::Wire { offset, error }
    }

    /// The next frame or rejected packet, or `None` when more bytes are needed. The frame borrows the
    /// decoder's buffer until the next call.
    pub fn next_frame(&mut self) -> Option<Result<FrameView<'_>, DecodeError>> {
        self.release();
        let max = self.config.max_packet_len;
        let avail = self.buf.get(self.start..).unwrap_or(&[]);
        match find_magic(avail) {
            None => {
                // Keep the longest tail that may be the beginning of a magic word.
                let keep = (1..MAGIC.len())
                    .rev()
                    .find(|&k| avail.len() >= k && avail.get(avail.len() - k..) == MAGIC.get(..k))
                    .unwrap_or(0);
                let drop = avail.len() - keep;
                self.skip(drop);
                return None;
            }
            Some(i) => self.skip(i),
        }
        let offset = self.base_offset + self.start as u64;
        let avail = self.buf.get(self.start..).unwrap_or(&[]);
        if avail.len() < field::HEADER_LEN {
            return None;
        }
        let header = match HeaderRepr::parse(&Header::new_unchecked(avail), max) {
            Ok(h) => h,
            Err(e) => return Some(Err(self.reject(offset, e))),
        };
        let total = header.total_packet_len as usize;
        // A magic word inside the claimed packet means this packet lost bytes: reject it there.
        let scan_start = self.scan_from.max(self.start + MAGIC.len());
        let scan_end = (self.start + total + MAGIC.len() - 1).min(self.buf.len());
        if let Some(rel) = self.buf.get(scan_start..scan_end).and_then(find_magic) {
            let got = scan_start + rel - self.start;
            self.stats.frames_rejected.cut += 1;
            self.skip(got);
            self.scan_from = 0;
            return Some(Err(DecodeError::Cut {
                offset,
                expected: header.total_packet_len,
                got,
            }));
        }
        if avail.len() < total {
            self.scan_from = self
                .buf
                .len()
                .saturating_sub(MAGIC.len() - 1)
                .max(self.start + MAGIC.len());
            return None;
        }
        self.scan_from = 0;
        let mut spans = [TlvSpan::default(); wire::MAX_TLVS as usize];
        let num_spans = match walk_tlvs(avail, &header, &mut spans) {
            Ok(n) => n,
            Err(e) => return Some(Err(self.reject(offset, e))),
        };
        self.stats.frames_accepted += 1;
        let frame_number = header.frame_number;
        if let Some(last) = self.last_frame_number {
            let expected = last.wrapping_add(1);
            if frame_number != expected && frame_number > last {
                self.stats.frame_gaps += 1;
                self.stats.frames_missing += u64::from(frame_number - expected);
            }
        }
        self.last_frame_number = Some(frame_number);
        self.consume = total;
        let packet = self.buf.get(self.start..self.start + total).unwrap_or(&[]);
        Some(Ok(FrameView::from_parts(packet, header, spans, num_spans)))
    }

    /// Ends the stream: bytes still buffered are counted as skipped, and a packet whose header was
    /// valid but whose end never came is counted as `truncated_at_end`. Returns the bytes dropped.
    pub fn finish(&mut self) -> usize {
        self.release();
        let avail = self.buf.get(self.start..).unwrap_or(&[]);
        let n = avail.len();
        if n >= field::HEADER_LEN
            && Header::new_unchecked(avail).has_magic()
            && HeaderRepr::parse(&Header::new_unchecked(avail), self.config.max_packet_len).is_ok()
        {
            self.stats.frames_rejected.truncated_at_end += 1;
        }
        self.skip(n);
        self.buf.clear();
        self.base_offset += self.start as u64;
        self.start = 0;
        self.scan_from = 0;
        n
    }

    /// Decodes a whole byte slice (any length), calling `f` for every frame or rejected packet. Does not
    /// call [`FrameDecoder::finish`], so a stream can be decoded in several slices.
    pub fn decode_all(&mut self, mut data: &[u8], mut f: impl FnMut(Result<FrameView<'_>, DecodeError>)) {
        loop {
            let n = self.push(data);
            data = data.get(n..).unwrap_or(&[]);
            while let Some(r) = self.next_frame() {
                f(r);
            }
            if data.is_empty() {
                break;
            }
        }
    }
}

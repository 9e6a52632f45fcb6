//! Byte-level views of the mmw demo's data-port packet, in the style of smoltcp's `wire` module.
//!
//! Two levels per structure: a borrowed view over bytes ([`Header`], [`Tlv`]) whose accessors read
//! fields at the byte ranges declared once in [`field`], and a plain value ([`HeaderRepr`]) parsed from
//! the view and emitted back into one. `new_checked` verifies the length once, so the accessors never
//! index out of bounds; [`HeaderRepr::parse`] validates meaning (SDK version, platform, lengths).
//!
//! **The accessor and parsing functions never panic**, whatever the bytes (held by tests and by the
//! `decoder` fuzz target).
//!
//! Everything is little-endian: the R4F writes its C structs raw to the UART (spec section 1).

use thiserror::Error;

/// Byte ranges of the fields, declared once (spec sections 1.1 and 1.2).
pub mod field {
    /// A byte range inside a header or TLV.
    pub type Field = core::ops::Range<usize>;

    /// `u16 magicWord[4] = {0x0102, 0x0304, 0x0506, 0x0708}`.
    pub const MAGIC: Field = 0..8;
    /// SDK version, `MAJOR<<24 | MINOR<<16 | BUGFIX<<8 | BUILD`.
    pub const VERSION: Field = 8..12;
    /// Whole packet length including header, TLVs and padding (multiple of 32).
    pub const TOTAL_PACKET_LEN: Field = 12..16;
    /// Platform, e.g. `0xA1843`.
    pub const PLATFORM: Field = 16..20;
    /// Frame counter, +1 per frame.
    pub const FRAME_NUMBER: Field = 20..24;
    /// R4F cycle counter (200 MHz) at transmission.
    pub const TIME_CPU_CYCLES: Field = 24..28;
    /// Number of detected objects.
    pub const NUM_DETECTED_OBJ: Field = 28..32;
    /// Number of TLVs that follow.
    pub const NUM_TLVS: Field = 32..36;
    /// Sub-frame number (0 unless advanced frame mode).
    pub const SUBFRAME_NUMBER: Field = 36..40;
    /// Length of the SDK 3.x frame header.
    pub const HEADER_LEN: usize = 40;

    /// TLV type.
    pub const TLV_TYPE: Field = 0..4;
    /// TLV payload length in bytes (excluding this 8-byte TLV header).
    pub const TLV_LENGTH: Field = 4..8;
    /// Length of the TLV header.
    pub const TLV_HEADER_LEN: usize = 8;
}

/// The magic word as it appears on the wire.
pub const MAGIC: [u8; 8] = [0x02, 0x01, 0x04, 0x03, 0x06, 0x05, 0x08, 0x07];
/// Packets are padded to a multiple of this many bytes.
pub const PACKET_ALIGN: usize = 32;
/// At most this many TLVs in one mmw demo packet (`MMWDEMO_OUTPUT_MSG_MAX` = 10).
pub const MAX_TLVS: u32 = 10;

/// Platform values of the boards whose SDK 3.x mmw demo shares this output format.
pub mod platform {
    /// xWR18xx (AWR1843BOOST, the project's board).
    pub const XWR18XX: u32 = 0xA1843;
    /// xWR68xx.
    pub const XWR68XX: u32 = 0xA6843;
    /// xWR16xx.
    pub const XWR16XX: u32 = 0xA1642;
    /// xWR14xx (SDK 1.x/2.x only; its header is 36 bytes).
    pub const XWR14XX: u32 = 0xA1443;
    /// Is `p` one of the platforms whose SDK 3.x packets this crate decodes?
    pub fn is_known(p: u32) -> bool {
        matches!(p, XWR18XX | XWR68XX | XWR16XX)
    }
    /// Is `p` the platform value of any TI mmWave part (used to recognise other labs' headers)?
    pub fn looks_like_platform(p: u32) -> bool {
        is_known(p) || p == XWR14XX || (p & 0xFFFF_0FFF) == 0x000A_0843
    }
}

/// Errors of the wire views and reprs. Each names the field that was wrong.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Error)]
pub enum WireError {
    /// The buffer is shorter than the structure.
    #[error("{what} needs {need} bytes, only {have} available")]
    Truncated {
        /// Which structure.
        what: &'static str,
        /// Bytes needed.
        need: usize,
        /// Bytes available.
        have: usize,
    },
    /// `magicWord` is not `02 01 04 03 06 05 08 07`.
    #[error("magicWord is not the mmw demo magic")]
    Magic,
    /// The packet is from SDK 1.x/2.x (different TLV 1 layout, no side info).
    #[error(
        "version 0x{version:08x}: an SDK {}.x packet; only the SDK 3.x mmw demo format is decoded",
        version >> 24
    )]
    LegacySdk {
        /// The `version` field.
        version: u32,
    },
    /// `version` major is newer than 3.
    #[error("version 0x{version:08x}: SDK major {} is not 3", version >> 24)]
    UnsupportedVersion {
        /// The `version` field.
        version: u32,
    },
    /// Another TI lab's packet (people counting / tracker, 52-byte header with the platform at offset 12).
    #[error(
        "people-counting/tracker lab packet (52-byte header, platform 0x{platform:x} at offset 12), not mmw demo output"
    )]
    PeopleCounting {
        /// The platform read at offset 12.
        platform: u32,
    },
    /// `platform` is not a known SDK 3.x mmw demo platform.
    #[error("platform 0x{platform:x} is not an xWR18xx/68xx/16xx mmw demo")]
    Platform {
        /// The `platform` field.
        platform: u32,
    },
    /// `totalPacketLen` is below 40, not a multiple of 32, or above the configured bound.
    #[error("totalPacketLen {len} is invalid (must be a multiple of 32 in 40..={max})")]
    PacketLength {
        /// The `totalPacketLen` field.
        len: u32,
        /// The configured bound.
        max: usize,
    },
    /// `numTLVs` exceeds 10.
    #[error("numTLVs {num} exceeds {MAX_TLVS}")]
    NumTlvs {
        /// The `numTLVs` field.
        num: u32,
    },
    /// A TLV's `length` runs past `totalPacketLen`.
    #[error("TLV {index} (type {tlv_type}): length {length} runs past totalPacketLen")]
    TlvOverrun {
        /// Index of the TLV in the packet.
        index: usize,
        /// Its type.
        tlv_type: u32,
        /// Its length field.
        length: u32,
    },
    /// A TLV's `length` does not fit its type (e.g. TLV 1 not 16·numDetectedObj, TLV 6 not 24).
    #[error("TLV {index} (type {tlv_type}): length {length} is wrong, expected {expected}")]
    TlvLength {
        /// Index of the TLV in the packet.
        index: usize,
        /// Its type.
        tlv_type: u32,
        /// Its length field.
        length: u32,
        /// What the type (and numDetectedObj) require.
        expected: &'static str,
    },
    /// The padding after the last TLV is not what the firmware sends (less than 32 bytes up to
    /// the next multiple of 32).
    #[error("totalPacketLen {total} does not match TLVs ending at {used} (padding must be < 32)")]
    Padding {
        /// Bytes used by header and TLVs.
        used: usize,
        /// The `totalPacketLen` field.
        total: usize,
    },
}

fn read_u32(b: &[u8], f: field::Field) -> u32 {
    match b.get(f).and_then(|s| <[u8; 4]>::try_from(s).ok()) {
        Some(a) => u32::from_le_bytes(a),
        None => 0,
    }
}

fn write_u32(b: &mut [u8], f: field::Field, v: u32) {
    if let Some(s) = b.get_mut(f) {
        s.copy_from_slice(&v.to_le_bytes());
    }
}

/// A read/write view of a 40-byte frame header.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Header<T: AsRef<[u8]>> {
    buffer: T,
}

impl<T: AsRef<[u8]>> Header<T> {
    /// Wraps a buffer without checking its length (accessors then read 0 for missing bytes).
    pub const fn new_unchecked(buffer: T) -> Header<T> {
        Header { buffer }
    }

    /// Wraps a buffer, checking it holds at least the 40 header bytes.
    pub fn new_checked(buffer: T) -> Result<Header<T>, WireError> {
        let h = Self::new_unchecked(buffer);
        h.check_len()?;
        Ok(h)
    }

    /// Checks the buffer holds at least the 40 header bytes.
    pub fn check_len(&self) -> Result<(), WireError> {
        let have = self.buffer.as_ref().len();
        if have < field::HEADER_LEN {
            return Err(WireError::Truncated {
                what: "frame header",
                need: field::HEADER_LEN,
                have,
            });
        }
        Ok(())
    }

    /// The underlying buffer.
    pub fn into_inner(self) -> T {
        self.buffer
    }

    /// Does the buffer start with the magic word?
    pub fn has_magic(&self) -> bool {
        self.buffer.as_ref().get(field::MAGIC) == Some(&MAGIC[..])
    }
    /// `version`.
    pub fn version(&self) -> u32 {
        read_u32(self.buffer.as_ref(), field::VERSION)
    }
    /// `totalPacketLen`.
    pub fn total_packet_len(&self) -> u32 {
        read_u32(self.buffer.as_ref(), field::TOTAL_PACKET_LEN)
    }
    /// `platform`.
    pub fn platform(&self) -> u32 {
        read_u32(self.buffer.as_ref(), field::PLATFORM)
    }
    /// `frameNumber`.
    pub fn frame_number(&self) -> u32 {
        read_u32(self.buffer.as_ref(), field::FRAME_NUMBER)
    }
    /// `timeCpuCycles`.
    pub fn time_cpu_cycles(&self) -> u32 {
        read_u32(self.buffer.as_ref(), field::TIME_CPU_CYCLES)
    }
    /// `numDetectedObj`.
    pub fn num_detected_obj(&self) -> u32 {
        read_u32(self.buffer.as_ref(), field::NUM_DETECTED_OBJ)
    }
    /// `numTLVs`.
    pub fn num_tlvs(&self) -> u32 {
        read_u32(self.buffer.as_ref(), field::NUM_TLVS)
    }
    /// `subFrameNumber`.
    pub fn subframe_number(&self) -> u32 {
        read_u32(self.buffer.as_ref(), field::SUBFRAME_NUMBER)
    }
}

impl<T: AsRef<[u8]> + AsMut<[u8]>> Header<T> {
    /// Writes the magic word.
    pub fn set_magic(&mut self) {
        if let Some(s) = self.buffer.as_mut().get_mut(field::MAGIC) {
            s.copy_from_slice(&MAGIC);
        }
    }
    /// Sets `version`.
    pub fn set_version(&mut self, v: u32) {
        write_u32(self.buffer.as_mut(), field::VERSION, v)
    }
    /// Sets `totalPacketLen`.
    pub fn set_total_packet_len(&mut self, v: u32) {
        write_u32(self.buffer.as_mut(), field::TOTAL_PACKET_LEN, v)
    }
    /// Sets `platform`.
    pub fn set_platform(&mut self, v: u32) {
        write_u32(self.buffer.as_mut(), field::PLATFORM, v)
    }
    /// Sets `frameNumber`.
    pub fn set_frame_number(&mut self, v: u32) {
        write_u32(self.buffer.as_mut(), field::FRAME_NUMBER, v)
    }
    /// Sets `timeCpuCycles`.
    pub fn set_time_cpu_cycles(&mut self, v: u32) {
        write_u32(self.buffer.as_mut(), field::TIME_CPU_CYCLES, v)
    }
    /// Sets `numDetectedObj`.
    pub fn set_num_detected_obj(&mut self, v: u32) {
        write_u32(self.buffer.as_mut(), field::NUM_DETECTED_OBJ, v)
    }
    /// Sets `numTLVs`.
    pub fn set_num_tlvs(&mut self, v: u32) {
        write_u32(self.buffer.as_mut(), field::NUM_TLVS, v)
    }
    /// Sets `subFrameNumber`.
    pub fn set_subframe_number(&mut self, v: u32) {
        write_u32(self.buffer.as_mut(), field::SUBFRAME_NUMBER, v)
    }
}

/// The parsed, validated frame header.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct HeaderRepr {
    /// SDK version (`0x03050004` = 3.5.0.4).
    pub version: u32,
    /// Whole packet length (header + TLVs + padding), a multiple of 32.
    pub total_packet_len: u32,
    /// Platform (`0xA1843` for the AWR1843).
    pub platform: u32,
    /// Frame counter (+1 per frame, not reset by sensorStop/sensorStart).
    pub frame_number: u32,
    /// R4F cycle counter at 200 MHz; wraps every ~21.5 s.
    pub time_cpu_cycles: u32,
    /// Number of detected objects.
    pub num_detected_obj: u32,
    /// Number of TLVs.
    pub num_tlvs: u32,
    /// Sub-frame number.
    pub subframe_number: u32,
}

impl HeaderRepr {
    /// Parses and validates a header: magic, SDK major 3 (SDK 1.x/2.x and people-counting packets are
    /// named as such), a known platform, `totalPacketLen` a multiple of 32 in `40..=max_packet_len`,
    /// and at most 10 TLVs.
    pub fn parse<T: AsRef<[u8]>>(h: &Header<T>, max_packet_len: usize) -> Result<HeaderRepr, WireError> {
        h.check_len()?;
        if !h.has_magic() {
            return Err(WireError::Magic);
        }
        let version = h.version();
        // Other labs put the platform at offset 12 where the mmw demo has totalPacketLen
        // (people counting: version, platform, timestamp, packetLength, ... 52 bytes with checksum).
        if platform::looks_like_platform(h.total_packet_len()) {
            return Err(WireError::PeopleCounting {
                platform: h.total_packet_len(),
            });
        }
        let major = version >> 24;
        if major < 3 {
            return Err(WireError::LegacySdk { version });
        }
        if major > 3 {
            return Err(WireError::UnsupportedVersion { version });
        }
        let platform = h.platform();
        if !platform::is_known(platform) {
            return Err(WireError::Platform { platform });
        }
        let len = h.total_packet_len();
        let len_ok = (len as usize) >= field::HEADER_LEN
            && (len as usize).is_multiple_of(PACKET_ALIGN)
            && (len as usize) <= max_packet_len;
        if !len_ok {
            return Err(WireError::PacketLength {
                len,
                max: max_packet_len,
            });
        }
        let num_tlvs = h.num_tlvs();
        if num_tlvs > MAX_TLVS {
            return Err(WireError::NumTlvs { num: num_tlvs });
        }
        Ok(HeaderRepr {
            version,
            total_packet_len: len,
            platform,
            frame_number: h.frame_number(),
            time_cpu_cycles: h.time_cpu_cycles(),
            num_detected_obj: h.num_detected_obj(),
            num_tlvs,
            subframe_number: h.subframe_number(),
        })
    }

    /// Writes this header (magic included) into a view.
    pub fn emit<T: AsRef<[u8]> + AsMut<[u8]>>(&self, h: &mut Header<T>) {
        h.set_magic();
        h.set_version(self.version);
        h.set_total_packet_len(self.total_packet_len);
        h.set_platform(self.platform);
        h.set_frame_number(self.frame_number);
        h.set_time_cpu_cycles(self.time_cpu_cycles);
        h.set_num_detected_obj(self.num_detected_obj);
        h.set_num_tlvs(self.num_tlvs);
        h.set_subframe_number(self.subframe_number);
    }
}

/// TLV types of the SDK 3.x mmw demo (spec section 2). Unknown values pass through.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum TlvType {
    /// 1: `N × {f32 x, y, z, velocity}`.
    DetectedPoints,
    /// 2: range profile, `u16` per range bin (Q9 log2 magnitude).
    RangeProfile,
    /// 3: noise profile, same format.
    NoiseProfile,
    /// 4: azimuth static heat map, `{i16 imag, i16 real}` per virtual antenna per range bin.
    AzimuthStaticHeatMap,
    /// 5: range-Doppler heat map, `u16` range-major.
    RangeDopplerHeatMap,
    /// 6: processing statistics, 6 × `u32`.
    Stats,
    /// 7: `N × {i16 snr, i16 noise}` in 0.1 dB.
    DetectedPointsSideInfo,
    /// 8: azimuth/elevation static heat map (AOP builds only).
    AzimuthElevationStaticHeatMap,
    /// 9: temperature report.
    TemperatureStats,
    /// Any other value (kept raw).
    Unknown(u32),
}

impl From<u32> for TlvType {
    fn from(v: u32) -> TlvType {
        match v {
            1 => TlvType::DetectedPoints,
            2 => TlvType::RangeProfile,
            3 => TlvType::NoiseProfile,
            4 => TlvType::AzimuthStaticHeatMap,
            5 => TlvType::RangeDopplerHeatMap,
            6 => TlvType::Stats,
            7 => TlvType::DetectedPointsSideInfo,
            8 => TlvType::AzimuthElevationStaticHeatMap,
            9 => TlvType::TemperatureStats,
            other => TlvType::Unknown(other),
        }
    }
}

impl From<TlvType> for u32 {
    fn from(t: TlvType) -> u32 {
        match t {
            TlvType::DetectedPoints => 1,
            TlvType::RangeProfile => 2,
            TlvType::NoiseProfile => 3,
            TlvType::AzimuthStaticHeatMap => 4,
            TlvType::RangeDopplerHeatMap => 5,
            TlvType::Stats => 6,
            TlvType::DetectedPointsSideInfo => 7,
            TlvType::AzimuthElevationStaticHeatMap => 8,
            TlvType::TemperatureStats => 9,
            TlvType::Unknown(v) => v,
        }
    }
}

/// Size of one `DPIF_PointCloudCartesian` (TLV 1 element).
pub const POINT_LEN: usize = 16;
/// Size of one `DPIF_PointCloudSideInfo` (TLV 7 element).
pub const SIDE_INFO_LEN: usize = 4;
/// Payload length of TLV 6.
pub const STATS_LEN: usize = 24;
/// Payload length of TLV 9.
pub const TEMPERATURE_LEN: usize = 28;

impl TlvType {
    /// Checks a payload length against the type (and `numDetectedObj` for types 1 and 7).
    pub fn check_length(self, index: usize, length: u32, num_detected_obj: u32) -> Result<(), WireError> {
        let l = length as u64;
        let n = num_detected_obj as u64;
        let (ok, expected) = match self {
            TlvType::DetectedPoints => (l == 16 * n, "16 * numDetectedObj"),
            TlvType::DetectedPointsSideInfo => (l == 4 * n, "4 * numDetectedObj"),
            TlvType::RangeProfile | TlvType::NoiseProfile | TlvType::RangeDopplerHeatMap => {
                (l.is_multiple_of(2), "a multiple of 2")
            }
            TlvType::AzimuthStaticHeatMap | TlvType::AzimuthElevationStaticHeatMap => {
                (l.is_multiple_of(4), "a multiple of 4")
            }
            TlvType::Stats => (l == STATS_LEN as u64, "24"),
            TlvType::TemperatureStats => (l == TEMPERATURE_LEN as u64, "28"),
            TlvType::Unknown(_) => (true, ""),
        };
        if ok {
            Ok(())
        } else {
            Err(WireError::TlvLength {
                index,
                tlv_type: self.into(),
                length,
                expected,
            })
        }
    }
}

/// A read/write view of one TLV (8-byte header and payload).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Tlv<T: AsRef<[u8]>> {
    buffer: T,
}

impl<T: AsRef<[u8]>> Tlv<T> {
    /// Wraps a buffer without checking.
    pub const fn new_unchecked(buffer: T) -> Tlv<T> {
        Tlv { buffer }
    }

    /// Wraps a buffer, checking it holds the TLV header and the whole payload `length` says.
    pub fn new_checked(buffer: T) -> Result<Tlv<T>, WireError> {
        let t = Self::new_unchecked(buffer);
        t.check_len()?;
        Ok(t)
    }

    /// Checks the buffer holds the TLV header and its whole payload.
    pub fn check_len(&self) -> Result<(), WireError> {
        let have = self.buffer.as_ref().len();
        if have < field::TLV_HEADER_LEN {
            return Err(WireError::Truncated {
                what: "TLV header",
                need: field::TLV_HEADER_LEN,
                have,
            });
        }
        let need = field::TLV_HEADER_LEN.saturating_add(self.length() as usize);
        if have < need {
            return Err(WireError::Truncated {
                what: "TLV payload",
                need,
                have,
            });
        }
        Ok(())
    }

    /// Raw `type`.
    pub fn raw_type(&self) -> u32 {
        read_u32(self.buffer.as_ref(), field::TLV_TYPE)
    }
    /// `type`.
    pub fn tlv_type(&self) -> TlvType {
        self.raw_type().into()
    }
    /// `length` (payload bytes).
    pub fn length(&self) -> u32 {
        read_u32(self.buffer.as_ref(), field::TLV_LENGTH)
    }
    /// Total size of this TLV on the wire (8 + length).
    pub fn total_len(&self) -> usize {
        field::TLV_HEADER_LEN.saturating_add(self.length() as usize)
    }
    /// The payload (empty if the buffer is shorter than `length` says; use `new_checked`).
    pub fn payload(&self) -> &[u8] {
        let end = self.total_len();
        self.buffer
            .as_ref()
            .get(field::TLV_HEADER_LEN..end)
            .unwrap_or(&[])
    }
}

impl<T: AsRef<[u8]> + AsMut<[u8]>> Tlv<T> {
    /// Sets `type`.
    pub fn set_tlv_type(&mut self, t: TlvType) {
        write_u32(self.buffer.as_mut(), field::TLV_TYPE, t.into())
    }
    /// Sets `length`.
    pub fn set_length(&mut self, v: u32) {
        write_u32(self.buffer.as_mut(), field::TLV_LENGTH, v)
    }
    /// The payload, mutable.
    pub fn payload_mut(&mut self) -> &mut [u8] {
        let end = self.total_len();
        self.buffer
            .as_mut()
            .get_mut(field::TLV_HEADER_LEN..end)
            .unwrap_or(&mut [])
    }
}

/// Position of the first magic word in `buf`, if any (SIMD search: this is the decoder's hot loop).
pub fn find_magic(buf: &[u8]) -> Option<usize> {
    static FINDER: std::sync::LazyLock<memchr::memmem::Finder<'static>> =
        std::sync::LazyLock::new(|| memchr::memmem::Finder::new(&MAGIC));
    FINDER.find(buf)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn header_round_trips_through_emit_and_parse() {
        let repr = HeaderRepr {
            version: 0x0306_0000,
            total_packet_len: 64,
            platform: platform::XWR18XX,
            frame_number: 7,
            time_cpu_cycles: 123,
            num_detected_obj: 0,
            num_tlvs: 1,
            subframe_number: 0,
        };
        let mut buf = [0u8; 40];
        repr.emit(&mut Header::new_unchecked(&mut buf[..]));
        let h = Header::new_checked(&buf[..]).unwrap();
        assert_eq!(HeaderRepr::parse(&h, 1024).unwrap(), repr);
    }

    #[test]
    fn short_buffers_are_errors_not_panics() {
        assert!(matches!(
            Header::new_checked(&[0u8; 39][..]),
            Err(WireError::Truncated { .. })
        ));
        let t = Tlv::new_unchecked(&[1u8, 0, 0, 0, 0xFF, 0xFF, 0xFF, 0xFF][..]);
        assert!(t.check_len().is_err());
        assert!(t.payload().is_empty());
        assert_eq!(Header::new_unchecked(&[][..]).version(), 0);
    }

    #[test]
    fn magic_is_found_after_partial_magic() {
        let mut v = vec![0x02, 0x01, 0x04, 0x02];
        v.extend_from_slice(&MAGIC);
        assert_eq!(find_magic(&v), Some(4));
        assert_eq!(find_magic(&MAGIC[..7]), None);
    }

    #[test]
    fn people_counting_header_with_platform_at_offset_12_is_named() {
        for p in [platform::XWR18XX, platform::XWR68XX, platform::XWR14XX] {
            let mut buf = [0u8; 52];
            buf[..8].copy_from_slice(&MAGIC);
            buf[8..12].copy_from_slice(&0x0305_0004u32.to_le_bytes());
            buf[12..16].copy_from_slice(&p.to_le_bytes());
            buf[20..24].copy_from_slice(&64u32.to_le_bytes());
            let e = HeaderRepr::parse(&Header::new_unchecked(&buf[..]), 4096).unwrap_err();
            assert_eq!(e, WireError::PeopleCounting { platform: p });
        }
    }

    #[test]
    fn tlv_type_keeps_unknown_values() {
        assert_eq!(TlvType::from(1020), TlvType::Unknown(1020));
        assert_eq!(u32::from(TlvType::from(1020)), 1020);
        for v in 1..=9 {
            assert_eq!(u32::from(TlvType::from(v)), v);
        }
    }
}

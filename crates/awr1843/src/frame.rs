//! Frames: the borrowed [`FrameView`] the decoder yields, the owned [`Frame`] (typed TLVs 1-9, unknown
//! kept raw) and its byte-exact encoder, and the [`Detection`] type the rest of radarmap consumes.

use crate::wire::{
    self, Header, HeaderRepr, PACKET_ALIGN, POINT_LEN, SIDE_INFO_LEN, Tlv, TlvType, WireError, field,
};

/// One detected point, merged with its side info.
///
/// Conventions (TI sensor frame, spec section 2): **x** to the right, **y** along boresight, **z** up, all
/// in metres from the antenna array. **Doppler** is the radial velocity in m/s, **positive when the target
/// moves away** from the radar. `range_m = sqrt(x² + y² + z²)`, `azimuth_rad = atan2(x, y)` (0 on
/// boresight, **positive to the right**), `elevation_rad = atan2(z, sqrt(x² + y²))` (positive up).
/// `snr_db` and `noise_db` come from TLV 7 (0.1 dB steps); when a frame has no TLV 7 they are `0.0` and
/// [`FrameView::has_side_info`] / [`Frame::has_side_info`] return `false`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Detection {
    /// Right of boresight, metres.
    pub x_m: f32,
    /// Along boresight, metres.
    pub y_m: f32,
    /// Up, metres.
    pub z_m: f32,
    /// Radial velocity, m/s, positive = moving away.
    pub doppler_mps: f32,
    /// Signal-to-noise ratio, dB (0.0 without TLV 7).
    pub snr_db: f32,
    /// Noise level, dB (0.0 without TLV 7).
    pub noise_db: f32,
    /// Distance from the sensor, metres.
    pub range_m: f32,
    /// `atan2(x, y)`, radians, positive to the right.
    pub azimuth_rad: f32,
    /// `atan2(z, hypot(x, y))`, radians, positive up.
    pub elevation_rad: f32,
}

impl Detection {
    /// Builds a detection from the TLV 1 values and, if present, the TLV 7 values.
    pub fn new(point: Point, side: Option<SideInfo>) -> Detection {
        let Point {
            x_m,
            y_m,
            z_m,
            doppler_mps,
        } = point;
        let (snr_db, noise_db) = side.map_or((0.0, 0.0), |s| (s.snr_db(), s.noise_db()));
        // sqrt rather than hypot: the values are metres (no overflow to guard against) and hypotf is
        // the decoder's most expensive call per point.
        let horizontal = (x_m * x_m + y_m * y_m).sqrt();
        Detection {
            x_m,
            y_m,
            z_m,
            doppler_mps,
            snr_db,
            noise_db,
            range_m: (x_m * x_m + y_m * y_m + z_m * z_m).sqrt(),
            azimuth_rad: x_m.atan2(y_m),
            elevation_rad: z_m.atan2(horizontal),
        }
    }
}

/// TLV 1 element: `DPIF_PointCloudCartesian`.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct Point {
    /// Right, metres.
    pub x_m: f32,
    /// Boresight, metres.
    pub y_m: f32,
    /// Up, metres.
    pub z_m: f32,
    /// Radial velocity, m/s, positive away.
    pub doppler_mps: f32,
}

/// TLV 7 element: `DPIF_PointCloudSideInfo`, raw 0.1 dB units as on the wire.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub struct SideInfo {
    /// SNR in 0.1 dB.
    pub snr_centi_db: i16,
    /// Noise in 0.1 dB.
    pub noise_centi_db: i16,
}

impl SideInfo {
    /// SNR in dB.
    pub fn snr_db(&self) -> f32 {
        f32::from(self.snr_centi_db) * 0.1
    }
    /// Noise in dB.
    pub fn noise_db(&self) -> f32 {
        f32::from(self.noise_centi_db) * 0.1
    }
}

/// TLV 4/8 element: `cmplx16ImRe_t`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub struct Complex16 {
    /// Imaginary part (first on the wire).
    pub imag: i16,
    /// Real part.
    pub real: i16,
}

/// TLV 6: processing statistics.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub struct Stats {
    /// Inter-frame processing time, µs.
    pub inter_frame_processing_time_us: u32,
    /// Time to transmit the previous frame's output, µs.
    pub transmit_output_time_us: u32,
    /// Inter-frame processing margin, µs.
    pub inter_frame_processing_margin_us: u32,
    /// Inter-chirp processing margin, µs (always 0 on HWA devices).
    pub inter_chirp_processing_margin_us: u32,
    /// Active frame CPU load, %.
    pub active_frame_cpu_load_pct: u32,
    /// Inter-frame CPU load, %.
    pub inter_frame_cpu_load_pct: u32,
}

/// TLV 9: temperature report (`rlRfTempData_t`), °C.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub struct Temperature {
    /// 0 when the report is valid.
    pub report_valid: i32,
    /// Time of the reading, ms since the RF start.
    pub time_ms: u32,
    /// RX0..RX3 sensors, °C.
    pub rx_c: [i16; 4],
    /// TX0..TX2 sensors, °C.
    pub tx_c: [i16; 3],
    /// Power management sensor, °C.
    pub pm_c: i16,
    /// Digital sensors, °C.
    pub dig_c: [i16; 2],
}

/// One TLV, typed.
#[derive(Clone, Debug, PartialEq)]
pub enum TlvRepr {
    /// 1: detected points.
    DetectedPoints(Vec<Point>),
    /// 2: range profile (Q9 log2 magnitude per range bin).
    RangeProfile(Vec<u16>),
    /// 3: noise profile.
    NoiseProfile(Vec<u16>),
    /// 4: azimuth static heat map.
    AzimuthStaticHeatMap(Vec<Complex16>),
    /// 5: range-Doppler heat map, range-major.
    RangeDopplerHeatMap(Vec<u16>),
    /// 6: statistics.
    Stats(Stats),
    /// 7: side info of the detected points.
    SideInfo(Vec<SideInfo>),
    /// 8: azimuth/elevation static heat map.
    AzimuthElevationStaticHeatMap(Vec<Complex16>),
    /// 9: temperature.
    Temperature(Temperature),
    /// Any other type, raw payload.
    Unknown {
        /// The type value.
        tlv_type: u32,
        /// The payload.
        payload: Vec<u8>,
    },
}

fn le_u16(b: &[u8], i: usize) -> u16 {
    match b.get(i..i + 2) {
        Some(&[a, c]) => u16::from_le_bytes([a, c]),
        _ => 0,
    }
}
fn le_i16(b: &[u8], i: usize) -> i16 {
    le_u16(b, i) as i16
}
fn le_u32(b: &[u8], i: usize) -> u32 {
    match b.get(i..i + 4) {
        Some(&[a, c, d, e]) => u32::from_le_bytes([a, c, d, e]),
        _ => 0,
    }
}
fn le_f32(b: &[u8], i: usize) -> f32 {
    f32::from_bits(le_u32(b, i))
}

fn point_at(chunk: &[u8]) -> Point {
    Point {
        x_m: le_f32(chunk, 0),
        y_m: le_f32(chunk, 4),
        z_m: le_f32(chunk, 8),
        doppler_mps: le_f32(chunk, 12),
    }
}
fn side_at(chunk: &[u8]) -> SideInfo {
    SideInfo {
        snr_centi_db: le_i16(chunk, 0),
        noise_centi_db: le_i16(chunk, 2),
    }
}
fn complex_at(chunk: &[u8]) -> Complex16 {
    Complex16 {
        imag: le_i16(chunk, 0),
        real: le_i16(chunk, 2),
    }
}

impl TlvRepr {
    /// The TLV's type.
    pub fn tlv_type(&self) -> TlvType {
        match self {
            TlvRepr::DetectedPoints(_) => TlvType::DetectedPoints,
            TlvRepr::RangeProfile(_) => TlvType::RangeProfile,
            TlvRepr::NoiseProfile(_) => TlvType::NoiseProfile,
            TlvRepr::AzimuthStaticHeatMap(_) => TlvType::AzimuthStaticHeatMap,
            TlvRepr::RangeDopplerHeatMap(_) => TlvType::RangeDopplerHeatMap,
            TlvRepr::Stats(_) => TlvType::Stats,
            TlvRepr::SideInfo(_) => TlvType::DetectedPointsSideInfo,
            TlvRepr::AzimuthElevationStaticHeatMap(_) => TlvType::AzimuthElevationStaticHeatMap,
            TlvRepr::Temperature(_) => TlvType::TemperatureStats,
            TlvRepr::Unknown { tlv_type, .. } => TlvType::from(*tlv_type),
        }
    }

    /// Parses a payload whose length has been checked by [`TlvType::check_length`]. Types 1-9 are typed;
    /// an unknown type is kept raw. Never panics: trailing bytes that do not make a whole element are
    /// ignored (the length check rejects them first).
    pub fn parse(tlv_type: TlvType, payload: &[u8]) -> TlvRepr {
        let u16s = || payload.chunks_exact(2).map(|c| le_u16(c, 0)).collect::<Vec<_>>();
        let cplx = || payload.chunks_exact(4).map(complex_at).collect::<Vec<_>>();
        match tlv_type {
            TlvType::DetectedPoints => {
                TlvRepr::DetectedPoints(payload.chunks_exact(POINT_LEN).map(point_at).collect())
            }
            TlvType::RangeProfile => TlvRepr::RangeProfile(u16s()),
            TlvType::NoiseProfile => TlvRepr::NoiseProfile(u16s()),
            TlvType::AzimuthStaticHeatMap => TlvRepr::AzimuthStaticHeatMap(cplx()),
            TlvType::RangeDopplerHeatMap => TlvRepr::RangeDopplerHeatMap(u16s()),
            TlvType::Stats => TlvRepr::Stats(Stats {
                inter_frame_processing_time_us: le_u32(payload, 0),
                transmit_output_time_us: le_u32(payload, 4),
                inter_frame_processing_margin_us: le_u32(payload, 8),
                inter_chirp_processing_margin_us: le_u32(payload, 12),
                active_frame_cpu_load_pct: le_u32(payload, 16),
                inter_frame_cpu_load_pct: le_u32(payload, 20),
            }),
            TlvType::DetectedPointsSideInfo => {
                TlvRepr::SideInfo(payload.chunks_exact(SIDE_INFO_LEN).map(side_at).collect())
            }
            TlvType::AzimuthElevationStaticHeatMap => TlvRepr::AzimuthElevationStaticHeatMap(cplx()),
            TlvType::TemperatureStats => {
                let t = |k: usize| le_i16(payload, 8 + 2 * k);
                TlvRepr::Temperature(Temperature {
                    report_valid: le_u32(payload, 0) as i32,
                    time_ms: le_u32(payload, 4),
                    rx_c: [t(0), t(1), t(2), t(3)],
                    tx_c: [t(4), t(5), t(6)],
                    pm_c: t(7),
                    dig_c: [t(8), t(9)],
                })
            }
            TlvType::Unknown(v) => TlvRepr::Unknown {
                tlv_type: v,
                payload: payload.to_vec(),
            },
        }
    }

    /// Payload length in bytes.
    pub fn payload_len(&self) -> usize {
        match self {
            TlvRepr::DetectedPoints(v) => POINT_LEN * v.len(),
            TlvRepr::RangeProfile(v) | TlvRepr::NoiseProfile(v) | TlvRepr::RangeDopplerHeatMap(v) => {
                2 * v.len()
            }
            TlvRepr::AzimuthStaticHeatMap(v) | TlvRepr::AzimuthElevationStaticHeatMap(v) => 4 * v.len(),
            TlvRepr::Stats(_) => wire::STATS_LEN,
            TlvRepr::SideInfo(v) => SIDE_INFO_LEN * v.len(),
            TlvRepr::Temperature(_) => wire::TEMPERATURE_LEN,
            TlvRepr::Unknown { payload, .. } => payload.len(),
        }
    }

    /// Appends the payload bytes to `out`.
    pub fn emit_payload(&self, out: &mut Vec<u8>) {
        match self {
            TlvRepr::DetectedPoints(v) => {
                for p in v {
                    for f in [p.x_m, p.y_m, p.z_m, p.doppler_mps] {
                        out.extend_from_slice(&f.to_le_bytes());
                    }
                }
            }
            TlvRepr::RangeProfile(v) | TlvRepr::NoiseProfile(v) | TlvRepr::RangeDopplerHeatMap(v) => {
                for x in v {
                    out.extend_from_slice(&x.to_le_bytes());
                }
            }
            TlvRepr::AzimuthStaticHeatMap(v) | TlvRepr::AzimuthElevationStaticHeatMap(v) => {
                for c in v {
                    out.extend_from_slice(&c.imag.to_le_bytes());
                    out.extend_from_slice(&c.real.to_le_bytes());
                }
            }
            TlvRepr::Stats(s) => {
                for x in [
                    s.inter_frame_processing_time_us,
                    s.transmit_output_time_us,
                    s.inter_frame_processing_margin_us,
                    s.inter_chirp_processing_margin_us,
                    s.active_frame_cpu_load_pct,
                    s.inter_frame_cpu_load_pct,
                ] {
                    out.extend_from_slice(&x.to_le_bytes());
                }
            }
            TlvRepr::SideInfo(v) => {
                for s in v {
                    out.extend_from_slice(&s.snr_centi_db.to_le_bytes());
                    out.extend_from_slice(&s.noise_centi_db.to_le_bytes());
                }
            }
            TlvRepr::Temperature(t) => {
                out.extend_from_slice(&t.report_valid.to_le_bytes());
                out.extend_from_slice(&t.time_ms.to_le_bytes());
                for x in t
                    .rx_c
                    .iter()
                    .chain(&t.tx_c)
                    .chain(std::iter::once(&t.pm_c))
                    .chain(&t.dig_c)
                {
                    out.extend_from_slice(&x.to_le_bytes());
                }
            }
            TlvRepr::Unknown { payload, .. } => out.extend_from_slice(payload),
        }
    }
}

/// Location of one TLV inside a packet.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub(crate) struct TlvSpan {
    pub(crate) raw_type: u32,
    /// Offset of the payload from the packet start.
    pub(crate) offset: u32,
    pub(crate) length: u32,
}

/// Walks and validates the TLVs of a packet whose header has been parsed. Returns the TLV spans.
pub(crate) fn walk_tlvs(
    packet: &[u8],
    header: &HeaderRepr,
    spans: &mut [TlvSpan; wire::MAX_TLVS as usize],
) -> Result<usize, WireError> {
    let total = header.total_packet_len as usize;
    let body = packet.get(..total).ok_or(WireError::Truncated {
        what: "packet",
        need: total,
        have: packet.len(),
    })?;
    let mut at = field::HEADER_LEN;
    let n = header.num_tlvs as usize;
    for (index, span) in spans.iter_mut().enumerate().take(n) {
        let rest = body.get(at..).unwrap_or(&[]);
        let tlv = Tlv::new_unchecked(rest);
        if rest.len() < field::TLV_HEADER_LEN {
            return Err(WireError::TlvOverrun {
                index,
                tlv_type: tlv.raw_type(),
                length: tlv.length(),
            });
        }
        if tlv.check_len().is_err() {
            return Err(WireError::TlvOverrun {
                index,
                tlv_type: tlv.raw_type(),
                length: tlv.length(),
            });
        }
        tlv.tlv_type()
            .check_length(index, tlv.length(), header.num_detected_obj)?;
        *span = TlvSpan {
            raw_type: tlv.raw_type(),
            offset: (at + field::TLV_HEADER_LEN) as u32,
            length: tlv.length(),
        };
        at += tlv.total_len();
    }
    if total != round_up_32(at) {
        return Err(WireError::Padding { used: at, total });
    }
    Ok(n)
}

/// Rounds up to the packet alignment (32 bytes).
pub fn round_up_32(n: usize) -> usize {
    n.div_ceil(PACKET_ALIGN) * PACKET_ALIGN
}

/// A decoded frame, borrowed from the decoder's buffer (no allocation). Valid until the next call
/// on the decoder.
#[derive(Clone, Copy, Debug)]
pub struct FrameView<'a> {
    packet: &'a [u8],
    header: HeaderRepr,
    spans: [TlvSpan; wire::MAX_TLVS as usize],
    num_spans: usize,
}

impl<'a> FrameView<'a> {
    /// Validates a whole packet (header and TLVs). `packet` may be longer than the packet.
    pub fn parse(packet: &'a [u8], max_packet_len: usize) -> Result<FrameView<'a>, WireError> {
        let header = HeaderRepr::parse(&Header::new_checked(packet)?, max_packet_len)?;
        let mut spans = [TlvSpan::default(); wire::MAX_TLVS as usize];
        let num_spans = walk_tlvs(packet, &header, &mut spans)?;
        let packet = packet.get(..header.total_packet_len as usize).unwrap_or(packet);
        Ok(FrameView {
            packet,
            header,
            spans,
            num_spans,
        })
    }

    pub(crate) fn from_parts(
        packet: &'a [u8],
        header: HeaderRepr,
        spans: [TlvSpan; wire::MAX_TLVS as usize],
        num_spans: usize,
    ) -> FrameView<'a> {
        FrameView {
            packet,
            header,
            spans,
            num_spans,
        }
    }

    /// The header.
    pub fn header(&self) -> &HeaderRepr {
        &self.header
    }
    /// `frameNumber`.
    pub fn frame_number(&self) -> u32 {
        self.header.frame_number
    }
    /// `subFrameNumber`.
    pub fn subframe_number(&self) -> u32 {
        self.header.subframe_number
    }
    /// The raw packet bytes (header, TLVs, padding).
    pub fn as_bytes(&self) -> &'a [u8] {
        self.packet
    }

    fn spans(&self) -> &[TlvSpan] {
        self.spans.get(..self.num_spans).unwrap_or(&[])
    }

    /// The TLVs in wire order: type and payload.
    pub fn tlvs(&self) -> impl Iterator<Item = (TlvType, &'a [u8])> + '_ {
        let packet = self.packet;
        self.spans().iter().map(move |s| {
            let start = s.offset as usize;
            (
                TlvType::from(s.raw_type),
                packet.get(start..start + s.length as usize).unwrap_or(&[]),
            )
        })
    }

    /// The TLV types in wire order.
    pub fn tlv_types(&self) -> impl Iterator<Item = TlvType> + '_ {
        self.spans().iter().map(|s| TlvType::from(s.raw_type))
    }

    /// Payload of the first TLV of this type.
    pub fn tlv(&self, t: TlvType) -> Option<&'a [u8]> {
        self.tlvs().find(|(ty, _)| *ty == t).map(|(_, p)| p)
    }

    /// Number of points in TLV 1 (0 when it is absent or empty).
    pub fn num_points(&self) -> usize {
        self.tlv(TlvType::DetectedPoints)
            .map_or(0, |p| p.len() / POINT_LEN)
    }

    /// Does the frame carry TLV 7 (SNR and noise per point)? A frame without points has none.
    pub fn has_side_info(&self) -> bool {
        self.tlv(TlvType::DetectedPointsSideInfo).is_some()
    }

    /// The raw TLV 7 entries (SNR and noise in 0.1 dB), empty when TLV 7 is absent.
    pub fn side_info(&self) -> impl Iterator<Item = SideInfo> + 'a {
        self.tlv(TlvType::DetectedPointsSideInfo)
            .unwrap_or(&[])
            .chunks_exact(SIDE_INFO_LEN)
            .map(side_at)
    }

    /// The detections: TLV 1 points merged with TLV 7 side info (zeros where TLV 7 is absent).
    pub fn detections(&self) -> impl ExactSizeIterator<Item = Detection> + 'a {
        let points = self.tlv(TlvType::DetectedPoints).unwrap_or(&[]);
        let side = self.tlv(TlvType::DetectedPointsSideInfo);
        points.chunks_exact(POINT_LEN).enumerate().map(move |(i, c)| {
            let s = side
                .and_then(|s| s.get(i * SIDE_INFO_LEN..(i + 1) * SIDE_INFO_LEN))
                .map(side_at);
            Detection::new(point_at(c), s)
        })
    }

    /// Range profile (TLV 2), raw Q9 values.
    pub fn range_profile(&self) -> impl Iterator<Item = u16> + 'a {
        self.tlv(TlvType::RangeProfile)
            .unwrap_or(&[])
            .chunks_exact(2)
            .map(|c| le_u16(c, 0))
    }

    /// Statistics (TLV 6), if present.
    pub fn stats(&self) -> Option<Stats> {
        match TlvRepr::parse(TlvType::Stats, self.tlv(TlvType::Stats)?) {
            TlvRepr::Stats(s) => Some(s),
            _ => None,
        }
    }

    /// Temperature (TLV 9), if present.
    pub fn temperature(&self) -> Option<Temperature> {
        match TlvRepr::parse(TlvType::TemperatureStats, self.tlv(TlvType::TemperatureStats)?) {
            TlvRepr::Temperature(t) => Some(t),
            _ => None,
        }
    }

    /// The owned, typed frame (allocates; for logging, tests and encoding).
    pub fn to_frame(&self) -> Frame {
        Frame {
            version: self.header.version,
            platform: self.header.platform,
            frame_number: self.header.frame_number,
            time_cpu_cycles: self.header.time_cpu_cycles,
            num_detected_obj: self.header.num_detected_obj,
            subframe_number: self.header.subframe_number,
            tlvs: self.tlvs().map(|(t, p)| TlvRepr::parse(t, p)).collect(),
        }
    }
}

/// How the encoder fills the 0..31 padding bytes.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Padding {
    /// Zeros.
    #[default]
    Zero,
    /// Non-zero garbage like the firmware's uninitialised stack array (deterministic from the seed).
    Garbage(u32),
}

/// An owned, typed frame. `total_packet_len` and `numTLVs` are derived when it is emitted.
#[derive(Clone, Debug, PartialEq)]
pub struct Frame {
    /// SDK version, e.g. `0x03050004`.
    pub version: u32,
    /// Platform, e.g. [`wire::platform::XWR18XX`].
    pub platform: u32,
    /// Frame counter.
    pub frame_number: u32,
    /// R4F cycle counter (200 MHz).
    pub time_cpu_cycles: u32,
    /// `numDetectedObj` (must match TLV 1 and TLV 7 when they are present).
    pub num_detected_obj: u32,
    /// Sub-frame number.
    pub subframe_number: u32,
    /// TLVs in wire order.
    pub tlvs: Vec<TlvRepr>,
}

/// SDK version the encoder uses by default (3.5.0.4, the most common in the real captures).
pub const DEFAULT_VERSION: u32 = 0x0305_0004;

impl Frame {
    /// A frame as the SDK 3.x xWR18xx demo sends it with `guiMonitor -1 1 ...`: TLV 1 (+ TLV 7 when there
    /// are points), `numDetectedObj` set. Add more TLVs with [`Frame::with_tlv`].
    pub fn from_detections(frame_number: u32, points: &[Point], side: &[SideInfo]) -> Frame {
        let mut tlvs = vec![TlvRepr::DetectedPoints(points.to_vec())];
        if !points.is_empty() {
            tlvs.push(TlvRepr::SideInfo(side.to_vec()));
        }
        Frame {
            version: DEFAULT_VERSION,
            platform: wire::platform::XWR18XX,
            frame_number,
            time_cpu_cycles: frame_number.wrapping_mul(20_000_000),
            num_detected_obj: points.len() as u32,
            subframe_number: 0,
            tlvs,
        }
    }

    /// Appends a TLV (builder style).
    pub fn with_tlv(mut self, tlv: TlvRepr) -> Frame {
        self.tlvs.push(tlv);
        self
    }

    /// Sets the cycle counter (builder style).
    pub fn with_time_cpu_cycles(mut self, cycles: u32) -> Frame {
        self.time_cpu_cycles = cycles;
        self
    }

    /// Packet length once emitted (header, TLVs, padding to 32).
    pub fn packet_len(&self) -> usize {
        round_up_32(
            field::HEADER_LEN
                + self
                    .tlvs
                    .iter()
                    .map(|t| field::TLV_HEADER_LEN + t.payload_len())
                    .sum::<usize>(),
        )
    }

    /// The header this frame is emitted with.
    pub fn header_repr(&self) -> HeaderRepr {
        HeaderRepr {
            version: self.version,
            total_packet_len: self.packet_len() as u32,
            platform: self.platform,
            frame_number: self.frame_number,
            time_cpu_cycles: self.time_cpu_cycles,
            num_detected_obj: self.num_detected_obj,
            num_tlvs: self.tlvs.len() as u32,
            subframe_number: self.subframe_number,
        }
    }

    /// Appends the byte-exact packet to `out`: header, TLVs in order, padding to a multiple of 32.
    /// The encoder writes what it is given; a frame that breaks the format (e.g. TLV 1 not matching
    /// `num_detected_obj`, more than 10 TLVs) is written as is, and the decoder will reject it.
    pub fn emit(&self, out: &mut Vec<u8>, padding: Padding) {
        let start = out.len();
        let mut header = [0u8; field::HEADER_LEN];
        self.header_repr()
            .emit(&mut Header::new_unchecked(&mut header[..]));
        out.extend_from_slice(&header);
        for tlv in &self.tlvs {
            out.extend_from_slice(&u32::from(tlv.tlv_type()).to_le_bytes());
            out.extend_from_slice(&(tlv.payload_len() as u32).to_le_bytes());
            tlv.emit_payload(out);
        }
        let used = out.len() - start;
        let pad = round_up_32(used) - used;
        match padding {
            Padding::Zero => out.resize(out.len() + pad, 0),
            Padding::Garbage(seed) => {
                // xorshift32: deterministic non-zero-ish garbage, never a magic word (no 0x02 byte).
                let mut s = seed | 1;
                for _ in 0..pad {
                    s ^= s << 13;
                    s ^= s >> 17;
                    s ^= s << 5;
                    let b = (s >> 24) as u8;
                    out.push(if b == wire::MAGIC[0] { 0xD9 } else { b });
                }
            }
        }
    }

    /// The packet as a new vector (zero padding).
    pub fn to_bytes(&self) -> Vec<u8> {
        let mut v = Vec::with_capacity(self.packet_len());
        self.emit(&mut v, Padding::Zero);
        v
    }

    /// Does the frame carry TLV 7?
    pub fn has_side_info(&self) -> bool {
        self.tlvs.iter().any(|t| matches!(t, TlvRepr::SideInfo(_)))
    }

    /// The detections (TLV 1 merged with TLV 7).
    pub fn detections(&self) -> Vec<Detection> {
        let points = self.tlvs.iter().find_map(|t| match t {
            TlvRepr::DetectedPoints(p) => Some(p.as_slice()),
            _ => None,
        });
        let side = self.tlvs.iter().find_map(|t| match t {
            TlvRepr::SideInfo(s) => Some(s.as_slice()),
            _ => None,
        });
        points
            .unwrap_or(&[])
            .iter()
            .enumerate()
            .map(|(i, p)| Detection::new(*p, side.and_then(|s| s.get(i)).copied()))
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn detection_conventions_azimuth_positive_right_elevation_positive_up() {
        let d = Detection::new(
            Point {
                x_m: 1.0,
                y_m: 1.0,
                z_m: 0.0,
                doppler_mps: 0.5,
            },
            None,
        );
        assert!((d.azimuth_rad - std::f32::consts::FRAC_PI_4).abs() < 1e-6);
        assert!((d.range_m - 2f32.sqrt()).abs() < 1e-6);
        assert_eq!(d.snr_db, 0.0);
        let up = Detection::new(
            Point {
                x_m: 0.0,
                y_m: 1.0,
                z_m: 1.0,
                doppler_mps: 0.0,
            },
            None,
        );
        assert!((up.elevation_rad - std::f32::consts::FRAC_PI_4).abs() < 1e-6);
        assert_eq!(up.azimuth_rad, 0.0);
    }

    #[test]
    fn emitted_frame_is_padded_to_32_and_parses_back() {
        let f = Frame::from_detections(
            5,
            &[Point {
                x_m: 0.5,
                y_m: 2.0,
                z_m: 0.1,
                doppler_mps: -0.2,
            }],
            &[SideInfo {
                snr_centi_db: 242,
                noise_centi_db: 893,
            }],
        );
        let mut bytes = Vec::new();
        f.emit(&mut bytes, Padding::Garbage(7));
        assert_eq!(bytes.len() % 32, 0);
        assert_eq!(bytes.len(), 40 + 8 + 16 + 8 + 4 + 20);
        let v = FrameView::parse(&bytes, 1 << 16).unwrap();
        assert_eq!(v.to_frame(), f);
        let d: Vec<_> = v.detections().collect();
        assert!((d[0].snr_db - 24.2).abs() < 1e-5);
        assert!((d[0].noise_db - 89.3).abs() < 1e-4);
    }
}

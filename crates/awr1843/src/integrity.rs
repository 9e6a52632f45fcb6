//! Catching corrupted bytes that the framing cannot: the demo's packets carry no checksum.
//!
//! A byte flipped inside a TLV payload keeps every length right, so the decoder accepts the frame; the point
//! it lands in becomes a ghost. But the out-of-box demo computes its point cloud on exact grids, and a
//! corrupted float falls off them (checked on every real capture in `../shared/fixtures/awr1843`):
//!
//! * range `sqrt(x² + y² + z²)` is `rangeIdx × rangeStep − rangeBias` (`AoAProcHWA_XYZestimation` in the
//!   SDK 3.x AoA DPU; the bias is `compRangeBiasAndRxChanPhase`'s first argument, 0 on an uncalibrated
//!   board, and a range below 0 is clamped to 0, which gives no point since `y` must be > 0), with
//!   `rangeStep = c·fs / (2·slope·numRangeBins)` computed as the firmware does: `c = 3e8` and the slope as the
//!   front end runs it, the `.cfg`'s value truncated to the frequency-slope LSB (`3.6 GHz × 900 / 2^26` per
//!   µs, [`SLOPE_LSB_HZ_PER_S`]); with the `.cfg`'s nominal slope the grid is off by up to 0.1 % and the
//!   check fails on real boards;
//! * `x / range` is `k × 2/64`: the angle FFT of the AoA DPU has 64 bins (`Wx = 2k/64`, `x = range·Wx`);
//! * `z` is exactly 0 unless the `.cfg` uses the elevation antenna (TX2, `channelCfg 15 7` on the AWR1843BOOST:
//!   `numVirtualAntElev > 0`). With it the firmware computes `Wz = atan2(azimuth peak × conj(elevation
//!   peak)) / π + 2·Wx`, wrapped into [−1, 1], and `z = range·Wz`: `Wz` is continuous, so z is **not** snapped
//!   to any grid; it must lie in the `aoaFovCfg` elevation limits (`sin(minElevation) ≤ Wz ≤
//!   sin(maxElevation)`), and `Wx` within `sqrt(1 − Wz²)·sin(azimuth limits)`; `y = sqrt(range² − x² − z²)`
//!   then agrees with both because the range check uses all three coordinates;
//! * the Doppler is `dopplerIdx × dopplerStep` (the velocity resolution of the `.cfg`), with
//!   `|dopplerIdx| <= numDopplerBins / 2` (the unambiguous range), or `numTx` times that with
//!   `extendedMaxVelocity` (the DPU picks one of `numTx` Doppler hypotheses:
//!   `dopplerIdx + (wrapStart + hypothesis) × numDopplerBins`);
//! * `multiObjBeamForming` lets one range-Doppler cell give two points (two angle peaks), so two points may
//!   share range and Doppler: nothing checks that points are distinct;
//! * SNR and noise (TLV 7, 0.1 dB) lie within what the detection chain produces ([`MIN_SNR_CENTI_DB`] ..
//!   [`MAX_SNR_CENTI_DB`], [`MIN_NOISE_CENTI_DB`] .. [`MAX_NOISE_CENTI_DB`]): a corrupted high byte moves them
//!   by a multiple of 25.6 dB, mostly out of these bands.
//!
//! The frame's layout is checked too: only the demo's TLV types, each at most once, TLV 1 whenever
//! `numDetectedObj > 0`, TLV 7 with the points exactly when the `.cfg`'s `guiMonitor` asks for it, sub-frame 0.
//!
//! A corruption that moves a point by more than about 0.1 mm (a fiftieth of the smallest cell) breaks one of
//! these, and the whole frame is then dropped (a lost frame, counted) rather than mapped. What passes is
//! removed by [`FrameView::canonical_detections`]: every accepted point is rebuilt from its integer range,
//! angle and Doppler indices, so a sub-tolerance change gives bit-identical points. With elevation the
//! measured `Wz = z / range` is kept as sent (it is continuous), and `z` and `y` are rebuilt from the snapped
//! range with it.
//!
//! The header is checked against the previous accepted frame by [`HeaderContinuity`] (state that the
//! caller keeps, as the daemon's deterministic core does): the frame number must advance by 1 to
//! [`MAX_FRAME_GAP`] frames and `timeCpuCycles` by that many frame periods, so a corrupted frame number
//! (RANSAC's seed in the core) or cycle counter is caught by the other field, while a real gap (dropped
//! frames) is accepted.
//!
//! What stays undetectable: the low byte of SNR (±25.5 dB within the band) and of noise; the sign of the
//! Doppler, and the Doppler times 2 or 4 or divided by them when it stays on the grid and in range (an
//! exponent bit); the sign of x (a mirrored point, still on every grid). These are measured in
//! `crates/daemon/NOTES.md`.

use crate::cfg::RadarParams;
use crate::frame::{Detection, FrameView, Point};
use crate::wire::{HeaderRepr, TlvType};

/// The firmware's speed of light (`MMWDEMO_SPEED_OF_LIGHT_IN_METERS_PER_SEC`).
pub const FIRMWARE_SPEED_OF_LIGHT_MPS: f64 = 3.0e8;
/// One LSB of `freqSlopeConst` on the 77 GHz front end, Hz/s: `3.6e9 × 900 / 2^26` Hz per µs.
pub const SLOPE_LSB_HZ_PER_S: f64 = 3.6e9 * 900.0 / 67_108_864.0 * 1e6;

/// Bins of the demo's angle FFT (`MMW_NUM_ANGLE_BINS` in the AoA DPU).
pub const ANGLE_FFT_BINS: u32 = 64;

/// Tolerance on `range / rangeStep` off an integer, in bins. Real captures stay within 2e-5 (float32
/// rounding of `idx × step` and of `y = sqrt(r² − x² − z²)`); a corrupted mantissa byte above the lowest
/// moves it by far more.
pub const RANGE_TOLERANCE_BINS: f64 = 5e-4;
/// Tolerance on `x / range × 32` off an integer.
pub const ANGLE_TOLERANCE_BINS: f64 = 5e-4;
/// Tolerance on the field-of-view limits of `x / range` and `z / range` (float32 rounding of the firmware's
/// `Wx`, `Wz` and of the coordinates).
pub const ANGLE_TOLERANCE: f64 = 1e-4;
/// Tolerance on `doppler / dopplerStep` off an integer.
pub const DOPPLER_TOLERANCE_BINS: f64 = 5e-4;
/// Lowest SNR of a detection, 0.1 dB: a CFAR detection is above its noise (real captures: 9.0 dB and up,
/// never below their `cfarCfg` threshold).
pub const MIN_SNR_CENTI_DB: i16 = 0;
/// Highest SNR, 0.1 dB (real captures: up to 62.2 dB; the simulator: see `crates/daemon/NOTES.md`).
pub const MAX_SNR_CENTI_DB: i16 = 900;
/// Lowest noise level, 0.1 dB (real captures: 48.3 dB and up; the simulator 59 dB and up).
pub const MIN_NOISE_CENTI_DB: i16 = 300;
/// Highest noise level, 0.1 dB (real captures: up to 111 dB).
pub const MAX_NOISE_CENTI_DB: i16 = 1500;
/// Largest frame-number step [`HeaderContinuity`] accepts (frames lost in between).
pub const MAX_FRAME_GAP: u32 = 1000;
/// Tolerance of `timeCpuCycles` against the frame period, as a fraction of the period (real captures:
/// within 0.3 %).
pub const FRAME_TIME_TOLERANCE: f64 = 0.1;
/// The R4F's cycle counter rate (`timeCpuCycles`).
pub const CPU_CYCLES_PER_S: f64 = 200e6;

/// The grids of one radar configuration.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Quantisation {
    /// Range bin width, m.
    pub range_step_m: f64,
    /// Doppler bin width, m/s.
    pub doppler_step_mps: f64,
    /// Largest range the configuration can report, m (plus one bin).
    pub max_range_m: f64,
    /// Largest |Doppler| the configuration can report (`numDopplerBins / 2` bins), m/s.
    pub max_velocity_mps: f64,
    /// Frame period, s (0: [`HeaderContinuity`] checks the frame number only).
    pub frame_period_s: f64,
    /// Whether frames with points carry TLV 7 (`guiMonitor` detected objects 1) or not (2); `None`: either.
    pub side_info: Option<bool>,
    /// `compRangeBiasAndRxChanPhase` rangeBias, m: `range = idx × step − bias`.
    pub range_bias_m: f64,
    /// The elevation antenna is used: z is continuous (within the elevation field of view), else exactly 0.
    pub elevation: bool,
    /// `extendedMaxVelocity` is on (already counted in `max_velocity_mps`).
    pub extended_max_velocity: bool,
    /// `multiObjBeamForming` is on (two points per range-Doppler cell possible; nothing to check).
    pub multi_obj_beam_forming: bool,
    /// `aoaFovCfg` azimuth limits as sines (the firmware's `minAzimuthSineVal`, `maxAzimuthSineVal`).
    pub azimuth_sine: (f64, f64),
    /// `aoaFovCfg` elevation limits as sines.
    pub elevation_sine: (f64, f64),
}

impl Default for Quantisation {
    /// A 2-TX configuration without bias, extended velocity or FOV limits; grids of 4 cm and 0.125 m/s.
    fn default() -> Quantisation {
        Quantisation {
            range_step_m: 0.04,
            doppler_step_mps: 0.125,
            max_range_m: 20.0,
            max_velocity_mps: 2.0,
            frame_period_s: 0.1,
            side_info: None,
            range_bias_m: 0.0,
            elevation: false,
            extended_max_velocity: false,
            multi_obj_beam_forming: false,
            azimuth_sine: (-1.0, 1.0),
            elevation_sine: (-1.0, 1.0),
        }
    }
}

impl Quantisation {
    /// From the `.cfg`'s derived parameters.
    pub fn from_params(p: &RadarParams) -> Quantisation {
        let slope_lsb = (p.slope_hz_per_s / SLOPE_LSB_HZ_PER_S).floor().max(1.0);
        let range_step_m = FIRMWARE_SPEED_OF_LIGHT_MPS * p.sample_rate_hz
            / (2.0 * slope_lsb * SLOPE_LSB_HZ_PER_S * f64::from(p.num_range_bins.max(1)));
        let hypotheses = if p.extended_max_velocity {
            p.num_tx.max(1)
        } else {
            1
        };
        let sine = |deg: f64| deg.clamp(-90.0, 90.0).to_radians().sin();
        let (a0, a1, e0, e1) = p.aoa_fov_deg;
        Quantisation {
            range_step_m,
            doppler_step_mps: p.velocity_resolution_mps,
            max_range_m: range_step_m * f64::from(p.num_range_bins.max(1) + 1),
            max_velocity_mps: p.velocity_resolution_mps
                * f64::from(p.num_doppler_bins.max(1))
                * f64::from(hypotheses)
                / 2.0,
            frame_period_s: p.frame_period_s,
            side_info: match p.detected_objects_mode {
                Some(1) => Some(true),
                Some(2) => Some(false),
                _ => None,
            },
            range_bias_m: p.range_bias_m,
            elevation: p.has_elevation,
            extended_max_velocity: p.extended_max_velocity,
            multi_obj_beam_forming: p.multi_obj_beam_forming,
            azimuth_sine: (sine(a0), sine(a1)),
            elevation_sine: (sine(e0), sine(e1)),
        }
    }

    /// The checks [`FrameView::check_integrity`] applies with this configuration, one line each (for
    /// `check-config` and `inspect`).
    pub fn checks(&self) -> Vec<String> {
        let mut v = Vec::new();
        v.push(if self.range_bias_m != 0.0 {
            format!(
                "range: (|p| + {:.4} m range bias) / {:.6} m is a whole range bin, 1 to {} m",
                self.range_bias_m, self.range_step_m, self.max_range_m
            )
        } else {
            format!(
                "range: |p| / {:.6} m is a whole range bin, 1 to {:.2} m",
                self.range_step_m, self.max_range_m
            )
        });
        v.push("azimuth: x / range on the 64-bin angle grid (2k/64)".to_string());
        if self.elevation {
            v.push(format!(
                "elevation (3 TX): z / range continuous within sin(aoaFovCfg elevation) [{:.3}, {:.3}], \
                 y = sqrt(range² − x² − z²) agrees through the range check",
                self.elevation_sine.0, self.elevation_sine.1
            ));
        } else {
            v.push("elevation: z exactly 0 (no elevation antenna in the .cfg)".to_string());
        }
        if self.azimuth_sine != (-1.0, 1.0) {
            v.push(format!(
                "field of view: x / range within sqrt(1 − Wz²) × [{:.3}, {:.3}] (aoaFovCfg azimuth)",
                self.azimuth_sine.0, self.azimuth_sine.1
            ));
        }
        v.push(format!(
            "Doppler: v / {:.4} m/s a whole Doppler bin, |v| <= {:.3} m/s{}",
            self.doppler_step_mps,
            self.max_velocity_mps,
            if self.extended_max_velocity {
                " (extendedMaxVelocity: numTx hypotheses)"
            } else {
                ""
            }
        ));
        if self.multi_obj_beam_forming {
            v.push("multiObjBeamForming: up to two points per range-Doppler cell (allowed)".to_string());
        }
        v.push(format!(
            "side info: SNR {}..{} and noise {}..{} (0.1 dB){}",
            MIN_SNR_CENTI_DB,
            MAX_SNR_CENTI_DB,
            MIN_NOISE_CENTI_DB,
            MAX_NOISE_CENTI_DB,
            match self.side_info {
                Some(true) => ", TLV 7 with every frame with points (guiMonitor 1)",
                Some(false) => ", no TLV 7 (guiMonitor 2)",
                None => "",
            }
        ));
        v.push(
            "layout: demo TLV types only, each once; TLV 1 when numDetectedObj > 0; sub-frame 0".to_string(),
        );
        if self.frame_period_s > 0.0 {
            v.push(format!(
                "header: frame number +1..+{MAX_FRAME_GAP} and timeCpuCycles the same number of {:.3} ms periods",
                self.frame_period_s * 1e3
            ));
        } else {
            v.push(format!("header: frame number +1..+{MAX_FRAME_GAP}"));
        }
        v
    }
}

/// Which integrity check a frame failed: the reason by which rejected frames are counted.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum IntegrityCheck {
    /// [`IntegrityError::NotFinite`].
    NotFinite,
    /// [`IntegrityError::Range`].
    Range,
    /// [`IntegrityError::Angle`].
    Angle,
    /// [`IntegrityError::Elevation`].
    Elevation,
    /// [`IntegrityError::FieldOfView`].
    FieldOfView,
    /// [`IntegrityError::Doppler`].
    Doppler,
    /// [`IntegrityError::SideInfo`].
    SideInfo,
    /// [`IntegrityError::TlvType`].
    TlvType,
    /// [`IntegrityError::Layout`].
    Layout,
    /// [`IntegrityError::Subframe`].
    Subframe,
    /// [`IntegrityError::Header`].
    Header,
}

impl IntegrityCheck {
    /// Every check, in a fixed order.
    pub const ALL: [IntegrityCheck; 11] = [
        IntegrityCheck::NotFinite,
        IntegrityCheck::Range,
        IntegrityCheck::Angle,
        IntegrityCheck::Elevation,
        IntegrityCheck::FieldOfView,
        IntegrityCheck::Doppler,
        IntegrityCheck::SideInfo,
        IntegrityCheck::TlvType,
        IntegrityCheck::Layout,
        IntegrityCheck::Subframe,
        IntegrityCheck::Header,
    ];

    /// A short name (`range`, `angle`, ...), for counters and JSON.
    pub fn name(self) -> &'static str {
        match self {
            IntegrityCheck::NotFinite => "not_finite",
            IntegrityCheck::Range => "range",
            IntegrityCheck::Angle => "angle",
            IntegrityCheck::Elevation => "elevation",
            IntegrityCheck::FieldOfView => "field_of_view",
            IntegrityCheck::Doppler => "doppler",
            IntegrityCheck::SideInfo => "side_info",
            IntegrityCheck::TlvType => "tlv_type",
            IntegrityCheck::Layout => "layout",
            IntegrityCheck::Subframe => "subframe",
            IntegrityCheck::Header => "header",
        }
    }

    /// What most likely makes many frames fail this check (a single one is a corrupted byte).
    pub fn likely_cause(self) -> &'static str {
        match self {
            IntegrityCheck::Range => {
                "the radar .cfg is not the one the board runs (profileCfg: slope, sample rate, samples), \
                 or the board applies a range bias the .cfg does not give (compRangeBiasAndRxChanPhase)"
            }
            IntegrityCheck::Angle | IntegrityCheck::FieldOfView => {
                "the radar .cfg is not the one the board runs (channelCfg, aoaFovCfg), or the board is not \
                 an xWR18xx/16xx/68xx out-of-box demo"
            }
            IntegrityCheck::Elevation => {
                "the board reports z (elevation antenna, 3 TX) while the .cfg has 2 TX, or z lies outside \
                 the .cfg's aoaFovCfg elevation: the .cfg is not the one the board runs"
            }
            IntegrityCheck::Doppler => {
                "the radar .cfg is not the one the board runs (frameCfg, chirps, extendedMaxVelocity)"
            }
            IntegrityCheck::Layout => "guiMonitor in the .cfg differs from the board's",
            IntegrityCheck::Header => {
                "frameCfg's frame period differs from the board's, or the radar restarted"
            }
            IntegrityCheck::Subframe => "the board runs an advanced-frame configuration",
            IntegrityCheck::NotFinite | IntegrityCheck::SideInfo | IntegrityCheck::TlvType => {
                "corrupted bytes on the data UART (wiring, baud rate, a second reader on the port)"
            }
        }
    }
}

/// Which check a frame failed.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum IntegrityError {
    /// A coordinate or the Doppler is NaN or infinite.
    #[error("point {index}: a coordinate or the Doppler is not finite")]
    NotFinite { index: usize },
    /// Range beyond the configuration's, or off its range grid.
    #[error("point {index}: range {range_m} m is not a range bin ({bins:.4} bins)")]
    Range { index: usize, range_m: f64, bins: f64 },
    /// `x / range` off the angle FFT grid.
    #[error("point {index}: direction cosine {value:.6} is not on the 64-bin angle grid")]
    Angle { index: usize, value: f64 },
    /// `z` not 0 without the elevation antenna, or `z / range` outside the elevation field of view.
    #[error("point {index}: z {z_m} m (z / range {value:.6}) where the .cfg allows {allowed}")]
    Elevation {
        index: usize,
        z_m: f64,
        value: f64,
        allowed: &'static str,
    },
    /// `x / range` outside the `aoaFovCfg` azimuth limits.
    #[error("point {index}: x / range {value:.6} outside the aoaFovCfg azimuth limits")]
    FieldOfView { index: usize, value: f64 },
    /// Doppler beyond the configuration's, or off its Doppler grid.
    #[error("point {index}: Doppler {doppler_mps} m/s is not a Doppler bin ({bins:.4} bins)")]
    Doppler {
        index: usize,
        doppler_mps: f64,
        bins: f64,
    },
    /// SNR or noise outside what the chain produces.
    #[error("point {index}: SNR {snr_centi_db} / noise {noise_centi_db} (0.1 dB) out of range")]
    SideInfo {
        index: usize,
        snr_centi_db: i16,
        noise_centi_db: i16,
    },
    /// A TLV type the demo does not send (a corrupted type word), or a type twice.
    #[error("TLV type {tlv_type} is unknown or repeated")]
    TlvType { tlv_type: u32 },
    /// `numDetectedObj > 0` without TLV 1, or TLV 7 present or missing against the `.cfg`'s `guiMonitor`.
    #[error("numDetectedObj {num_detected_obj}: TLV 1 present {points}, TLV 7 present {side_info}")]
    Layout {
        num_detected_obj: u32,
        points: bool,
        side_info: bool,
    },
    /// Sub-frame number not 0 (the configuration has no advanced frames).
    #[error("sub-frame {subframe}")]
    Subframe { subframe: u32 },
    /// Frame number and `timeCpuCycles` do not follow the previous accepted frame.
    #[error(
        "frame {frame_number} (cycles {time_cpu_cycles}) does not follow frame {previous_frame_number} \
         (cycles {previous_time_cpu_cycles})"
    )]
    Header {
        frame_number: u32,
        time_cpu_cycles: u32,
        previous_frame_number: u32,
        previous_time_cpu_cycles: u32,
    },
}

impl IntegrityError {
    /// The check that failed.
    pub fn check(&self) -> IntegrityCheck {
        match self {
            IntegrityError::NotFinite { .. } => IntegrityCheck::NotFinite,
            IntegrityError::Range { .. } => IntegrityCheck::Range,
            IntegrityError::Angle { .. } => IntegrityCheck::Angle,
            IntegrityError::Elevation { .. } => IntegrityCheck::Elevation,
            IntegrityError::FieldOfView { .. } => IntegrityCheck::FieldOfView,
            IntegrityError::Doppler { .. } => IntegrityCheck::Doppler,
            IntegrityError::SideInfo { .. } => IntegrityCheck::SideInfo,
            IntegrityError::TlvType { .. } => IntegrityCheck::TlvType,
            IntegrityError::Layout { .. } => IntegrityCheck::Layout,
            IntegrityError::Subframe { .. } => IntegrityCheck::Subframe,
            IntegrityError::Header { .. } => IntegrityCheck::Header,
        }
    }
}

fn off_grid(value: f64) -> f64 {
    (value - value.round()).abs()
}

/// The indices of a point that passed the check: range bin, angle bin of x, `Wz = z / range` (continuous;
/// 0 without elevation), Doppler bin.
fn indices(d: &Detection, q: &Quantisation) -> (i64, i64, f64, i64) {
    let (x, y, z, v) = (
        f64::from(d.x_m),
        f64::from(d.y_m),
        f64::from(d.z_m),
        f64::from(d.doppler_mps),
    );
    let r = (x * x + y * y + z * z).sqrt();
    let half = f64::from(ANGLE_FFT_BINS / 2);
    let (kx, wz) = if r > 0.0 {
        (
            (x / r * half).round() as i64,
            if q.elevation { z / r } else { 0.0 },
        )
    } else {
        (0, 0.0)
    };
    (
        ((r + q.range_bias_m) / q.range_step_m).round() as i64,
        kx,
        wz,
        (v / q.doppler_step_mps).round() as i64,
    )
}

/// The point of the given indices, computed as the demo does: `range = idx × step − bias` (clamped at 0),
/// `x = range × 2k/64`, `z = range × Wz`, `y = sqrt(range² − x² − z²)`, `doppler = idx × dopplerStep`, in
/// f64, then f32.
fn grid_point(q: &Quantisation, (ri, kx, wz, vi): (i64, i64, f64, i64)) -> Point {
    let bins = f64::from(ANGLE_FFT_BINS);
    let range = (ri as f64 * q.range_step_m - q.range_bias_m).max(0.0);
    let x = range * (2.0 * kx as f64 / bins);
    let z = range * wz;
    let y = (range * range - x * x - z * z).max(0.0).sqrt();
    Point {
        x_m: x as f32,
        y_m: y as f32,
        z_m: z as f32,
        doppler_mps: (vi as f64 * q.doppler_step_mps) as f32,
    }
}

impl FrameView<'_> {
    /// Checks the frame's layout and every detection against the configuration's grids (module docs). `Ok`
    /// for a frame with no points.
    pub fn check_integrity(&self, q: &Quantisation) -> Result<(), IntegrityError> {
        let h = self.header();
        if h.subframe_number != 0 {
            return Err(IntegrityError::Subframe {
                subframe: h.subframe_number,
            });
        }
        let mut seen = 0u32;
        for t in self.tlv_types() {
            let raw = u32::from(t);
            if matches!(t, TlvType::Unknown(_)) || raw >= 32 || seen & (1 << raw) != 0 {
                return Err(IntegrityError::TlvType { tlv_type: raw });
            }
            seen |= 1 << raw;
        }
        let points = self.tlv(TlvType::DetectedPoints).is_some();
        let side_info = self.has_side_info();
        let n = h.num_detected_obj;
        let side_ok = match q.side_info {
            _ if n == 0 => true,
            Some(expected) => side_info == expected,
            None => true,
        };
        if (n > 0 && !points) || !side_ok {
            return Err(IntegrityError::Layout {
                num_detected_obj: n,
                points,
                side_info,
            });
        }
        for (index, d) in self.detections().enumerate() {
            let (x, y, z, v) = (
                f64::from(d.x_m),
                f64::from(d.y_m),
                f64::from(d.z_m),
                f64::from(d.doppler_mps),
            );
            if !(x.is_finite() && y.is_finite() && z.is_finite() && v.is_finite()) {
                return Err(IntegrityError::NotFinite { index });
            }
            let r = (x * x + y * y + z * z).sqrt();
            let bins = (r + q.range_bias_m) / q.range_step_m;
            // Bin 0 is the DC bin (`calibDcRangeSig` removes it): a point there is a corrupted coordinate.
            // A range clamped to 0 by the bias gives no point (the firmware needs y > 0).
            if r > q.max_range_m || r <= 0.0 || bins < 0.5 || off_grid(bins) > RANGE_TOLERANCE_BINS || y < 0.0
            {
                return Err(IntegrityError::Range {
                    index,
                    range_m: r,
                    bins,
                });
            }
            // Index 0 is an exact 0.0 (`idx × step`): a value near 0 but not 0 is a corrupted exponent.
            let half = f64::from(ANGLE_FFT_BINS / 2);
            let wx = x / r;
            // Bin ±32 (Wx = ∓1) leaves `range² − x² − z² <= 0`, which the firmware drops (it needs y > 0).
            if off_grid(wx * half) > ANGLE_TOLERANCE_BINS
                || (x != 0.0 && (wx * half).round() == 0.0)
                || (wx * half).round().abs() >= half
            {
                return Err(IntegrityError::Angle { index, value: wx });
            }
            let wz = z / r;
            let limit_scale = if q.elevation {
                let (lo, hi) = q.elevation_sine;
                if wz < lo - ANGLE_TOLERANCE || wz > hi + ANGLE_TOLERANCE {
                    return Err(IntegrityError::Elevation {
                        index,
                        z_m: z,
                        value: wz,
                        allowed: "z / range within the aoaFovCfg elevation limits",
                    });
                }
                (1.0 - wz * wz).max(0.0).sqrt()
            } else {
                if z != 0.0 {
                    return Err(IntegrityError::Elevation {
                        index,
                        z_m: z,
                        value: wz,
                        allowed: "z = 0 only (no elevation antenna)",
                    });
                }
                1.0
            };
            let (lo, hi) = q.azimuth_sine;
            if wx < limit_scale * lo - ANGLE_TOLERANCE || wx > limit_scale * hi + ANGLE_TOLERANCE {
                return Err(IntegrityError::FieldOfView { index, value: wx });
            }
            let vbins = v / q.doppler_step_mps;
            let max_bins = q.max_velocity_mps / q.doppler_step_mps;
            if vbins.abs() > max_bins + DOPPLER_TOLERANCE_BINS
                || off_grid(vbins) > DOPPLER_TOLERANCE_BINS
                || (v != 0.0 && vbins.round() == 0.0)
            {
                return Err(IntegrityError::Doppler {
                    index,
                    doppler_mps: v,
                    bins: vbins,
                });
            }
        }
        if side_info {
            for (index, s) in self.side_info().enumerate() {
                if !(MIN_SNR_CENTI_DB..=MAX_SNR_CENTI_DB).contains(&s.snr_centi_db)
                    || !(MIN_NOISE_CENTI_DB..=MAX_NOISE_CENTI_DB).contains(&s.noise_centi_db)
                {
                    return Err(IntegrityError::SideInfo {
                        index,
                        snr_centi_db: s.snr_centi_db,
                        noise_centi_db: s.noise_centi_db,
                    });
                }
            }
        }
        Ok(())
    }

    /// The detections of a frame that passed [`FrameView::check_integrity`], each point rebuilt from its
    /// range, angle and Doppler indices (SNR and noise as sent): a change below the check's tolerance gives
    /// bit-identical detections, and `-0.0` becomes `0.0`. On the simulator's frames this is the identity.
    pub fn canonical_detections<'q>(
        &self,
        q: &'q Quantisation,
    ) -> impl ExactSizeIterator<Item = Detection> + 'q
    where
        Self: 'q,
    {
        let mut side = self.has_side_info().then(|| self.side_info());
        self.detections().map(move |d| {
            let s = side.as_mut().and_then(Iterator::next);
            Detection::new(grid_point(q, indices(&d, q)), s)
        })
    }
}

/// What [`HeaderContinuity::check`] found.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Continuity {
    /// No previous accepted frame: nothing to check against.
    First,
    /// The frame follows the previous accepted one after `gap_frames` frames (1: the next frame).
    Follows { gap_frames: u32 },
    /// The frame does not follow the previous accepted one but does follow the frame before it, which did
    /// not follow either (the radar restarted, or was gone for longer than [`MAX_FRAME_GAP`]): two headers
    /// agree, the sequence starts over.
    Resynced { gap_frames: u32 },
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Anchor {
    frame_number: u32,
    time_cpu_cycles: u32,
    version: u32,
    platform: u32,
}

impl Anchor {
    fn of(h: &HeaderRepr) -> Anchor {
        Anchor {
            frame_number: h.frame_number,
            time_cpu_cycles: h.time_cpu_cycles,
            version: h.version,
            platform: h.platform,
        }
    }
}

/// Header redundancy across frames: the frame number and the cycle counter must advance together (module
/// docs). Deterministic: its state is the last accepted header and the last header that did not follow it.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct HeaderContinuity {
    /// Frame period, s (0: the cycle counter is not checked).
    frame_period_s: f64,
    last: Option<Anchor>,
    pending: Option<Anchor>,
}

impl HeaderContinuity {
    /// For a configuration's frame period.
    pub fn new(frame_period_s: f64) -> HeaderContinuity {
        HeaderContinuity {
            frame_period_s: if frame_period_s.is_finite() {
                frame_period_s.max(0.0)
            } else {
                0.0
            },
            last: None,
            pending: None,
        }
    }

    /// The frame-number step from `a` to `h`, if `h` follows `a`: same version and platform, 1 to
    /// [`MAX_FRAME_GAP`] frames later, and the cycle counter that many periods later (modulo 2^32).
    fn follows(&self, a: &Anchor, h: &HeaderRepr) -> Option<u32> {
        let d = h.frame_number.wrapping_sub(a.frame_number);
        if a.version != h.version || a.platform != h.platform || !(1..=MAX_FRAME_GAP).contains(&d) {
            return None;
        }
        if self.frame_period_s > 0.0 {
            let period_cycles = self.frame_period_s * CPU_CYCLES_PER_S;
            let wrap = 4_294_967_296.0;
            let expected = (f64::from(d) * period_cycles).rem_euclid(wrap);
            let actual = f64::from(h.time_cpu_cycles.wrapping_sub(a.time_cpu_cycles));
            let mut off = (actual - expected).rem_euclid(wrap);
            if off > wrap / 2.0 {
                off = wrap - off;
            }
            if off > FRAME_TIME_TOLERANCE * period_cycles {
                return None;
            }
        }
        Some(d)
    }

    /// Whether the header may be accepted. Does not change the state: call [`HeaderContinuity::accept`]
    /// when the frame is accepted, [`HeaderContinuity::reject`] when it is not.
    pub fn check(&self, h: &HeaderRepr) -> Result<Continuity, IntegrityError> {
        let Some(last) = &self.last else {
            return Ok(Continuity::First);
        };
        if let Some(gap_frames) = self.follows(last, h) {
            return Ok(Continuity::Follows { gap_frames });
        }
        if let Some(p) = &self.pending
            && let Some(gap_frames) = self.follows(p, h)
        {
            return Ok(Continuity::Resynced { gap_frames });
        }
        Err(IntegrityError::Header {
            frame_number: h.frame_number,
            time_cpu_cycles: h.time_cpu_cycles,
            previous_frame_number: last.frame_number,
            previous_time_cpu_cycles: last.time_cpu_cycles,
        })
    }

    /// Records an accepted frame's header.
    pub fn accept(&mut self, h: &HeaderRepr) {
        self.last = Some(Anchor::of(h));
        self.pending = None;
    }

    /// Records the header of a frame that was not accepted: if it does not follow the last accepted frame,
    /// it is the candidate a later frame may resynchronise on.
    pub fn reject(&mut self, h: &HeaderRepr) {
        let follows = self.last.as_ref().and_then(|l| self.follows(l, h)).is_some();
        if !follows {
            self.pending = Some(Anchor::of(h));
        }
    }
}

//! Catching corrupted bytes that the framing cannot: the demo's packets carry no checksum.
//!
//! A byte flipped inside a TLV payload keeps every length right, so the decoder accepts the frame; the point
//! it lands in becomes a ghost. But the out-of-box demo computes its point cloud on exact grids, and a
//! corrupted float falls off them (checked on every real capture in `../shared/fixtures/awr1843`):
//!
//! * range `sqrt(x² + y² + z²)` is `rangeIdx × rangeStep`, with `rangeStep = c·fs / (2·slope·numRangeBins)`
//!   computed as the firmware does: `c = 3e8` and the slope as the front end runs it, the `.cfg`'s value
//!   truncated to the frequency-slope LSB (`3.6 GHz × 900 / 2^26` per µs, [`SLOPE_LSB_HZ_PER_S`]); with the
//!   `.cfg`'s nominal slope the grid is off by up to 0.1 % and the check fails on real boards;
//! * `x / range` and `z / range` are `k × 2/64`: the angle FFT of the AoA DPU has 64 bins
//!   (`wx = 2k/64`, `x = range·wx`);
//! * the Doppler is `dopplerIdx × dopplerStep` (the velocity resolution of the `.cfg`), with
//!   `|dopplerIdx| <= numDopplerBins / 2` (the unambiguous range);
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
//! angle and Doppler indices, so a sub-tolerance change gives bit-identical points.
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
/// Tolerance on `x / range × 32` (and z) off an integer.
pub const ANGLE_TOLERANCE_BINS: f64 = 5e-4;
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
}

impl Quantisation {
    /// From the `.cfg`'s derived parameters.
    pub fn from_params(p: &RadarParams) -> Quantisation {
        let slope_lsb = (p.slope_hz_per_s / SLOPE_LSB_HZ_PER_S).floor().max(1.0);
        let range_step_m = FIRMWARE_SPEED_OF_LIGHT_MPS * p.sample_rate_hz
            / (2.0 * slope_lsb * SLOPE_LSB_HZ_PER_S * f64::from(p.num_range_bins.max(1)));
        Quantisation {
            range_step_m,
            doppler_step_mps: p.velocity_resolution_mps,
            max_range_m: range_step_m * f64::from(p.num_range_bins.max(1) + 1),
            max_velocity_mps: p.velocity_resolution_mps * f64::from(p.num_doppler_bins.max(1)) / 2.0,
            frame_period_s: p.frame_period_s,
            side_info: match p.detected_objects_mode {
                Some(1) => Some(true),
                Some(2) => Some(false),
                _ => None,
            },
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
    /// `x / range` or `z / range` off the angle FFT grid.
    #[error("point {index}: direction cosine {value:.6} is not on the 64-bin angle grid")]
    Angle { index: usize, value: f64 },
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

fn off_grid(value: f64) -> f64 {
    (value - value.round()).abs()
}

/// The integer indices of a point that passed the check: range bin, angle bins of x and z, Doppler bin.
fn indices(d: &Detection, q: &Quantisation) -> (i64, i64, i64, i64) {
    let (x, y, z, v) = (
        f64::from(d.x_m),
        f64::from(d.y_m),
        f64::from(d.z_m),
        f64::from(d.doppler_mps),
    );
    let r = (x * x + y * y + z * z).sqrt();
    let half = f64::from(ANGLE_FFT_BINS / 2);
    let (kx, kz) = if r > 0.0 {
        ((x / r * half).round() as i64, (z / r * half).round() as i64)
    } else {
        (0, 0)
    };
    (
        (r / q.range_step_m).round() as i64,
        kx,
        kz,
        (v / q.doppler_step_mps).round() as i64,
    )
}

/// The point of the given indices, computed as the demo (and the simulator) does: `range = idx × step`,
/// `x = range × 2k/64`, `y = sqrt(range² − x² − z²)`, `doppler = idx × dopplerStep`, in f64, then f32.
fn grid_point(q: &Quantisation, (ri, kx, kz, vi): (i64, i64, i64, i64)) -> Point {
    let bins = f64::from(ANGLE_FFT_BINS);
    let range = ri as f64 * q.range_step_m;
    let x = range * (2.0 * kx as f64 / bins);
    let z = range * (2.0 * kz as f64 / bins);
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
            let bins = r / q.range_step_m;
            // Bin 0 is the DC bin (`calibDcRangeSig` removes it): a point there is a corrupted coordinate.
            if r > q.max_range_m || bins < 0.5 || off_grid(bins) > RANGE_TOLERANCE_BINS || y < 0.0 {
                return Err(IntegrityError::Range {
                    index,
                    range_m: r,
                    bins,
                });
            }
            // Index 0 is an exact 0.0 (`idx × step`): a value near 0 but not 0 is a corrupted exponent.
            let half = f64::from(ANGLE_FFT_BINS / 2);
            for (value, raw) in [(x / r, x), (z / r, z)] {
                if off_grid(value * half) > ANGLE_TOLERANCE_BINS
                    || (raw != 0.0 && (value * half).round() == 0.0)
                {
                    return Err(IntegrityError::Angle { index, value });
                }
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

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
//! * the Doppler is `dopplerIdx × dopplerStep` (the velocity resolution of the `.cfg`);
//! * SNR and noise (TLV 7, 0.1 dB) lie within what the detection chain can produce.
//!
//! A corruption that moves a point by more than about 0.1 mm (a fiftieth of the smallest cell) breaks one of these, and the whole frame is then
//! dropped (a lost frame, counted) rather than mapped. What stays undetectable: the lowest mantissa byte of
//! a coordinate (a shift far below any cell), and the low byte of SNR or noise (their high bytes are checked).

use crate::cfg::RadarParams;
use crate::frame::FrameView;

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
/// Highest SNR the detection chain reports, 0.1 dB (observed: up to 62 dB).
pub const MAX_SNR_CENTI_DB: i16 = 1200;
/// Highest noise level, 0.1 dB (observed: 42 to 111 dB).
pub const MAX_NOISE_CENTI_DB: i16 = 2500;

/// The grids of one radar configuration.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Quantisation {
    /// Range bin width, m.
    pub range_step_m: f64,
    /// Doppler bin width, m/s.
    pub doppler_step_mps: f64,
    /// Largest range the configuration can report, m (plus one bin).
    pub max_range_m: f64,
    /// Largest |Doppler| the configuration can report, m/s (plus one bin).
    pub max_velocity_mps: f64,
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
            max_velocity_mps: p.velocity_resolution_mps * f64::from(p.num_doppler_bins.max(1)) / 2.0
                + p.velocity_resolution_mps,
        }
    }
}

/// Which check a detection failed.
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
}

fn off_grid(value: f64) -> f64 {
    (value - value.round()).abs()
}

impl FrameView<'_> {
    /// Checks every detection against the configuration's grids (module docs). `Ok` for a frame with no
    /// points.
    pub fn check_integrity(&self, q: &Quantisation) -> Result<(), IntegrityError> {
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
            if r > 0.0 {
                let half = f64::from(ANGLE_FFT_BINS / 2);
                for value in [x / r, z / r] {
                    if off_grid(value * half) > ANGLE_TOLERANCE_BINS {
                        return Err(IntegrityError::Angle { index, value });
                    }
                }
            }
            let vbins = v / q.doppler_step_mps;
            if v.abs() > q.max_velocity_mps || off_grid(vbins) > DOPPLER_TOLERANCE_BINS {
                return Err(IntegrityError::Doppler {
                    index,
                    doppler_mps: v,
                    bins: vbins,
                });
            }
        }
        if self.has_side_info() {
            for (index, s) in self.side_info().enumerate() {
                if !(0..=MAX_SNR_CENTI_DB).contains(&s.snr_centi_db)
                    || !(0..=MAX_NOISE_CENTI_DB).contains(&s.noise_centi_db)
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
}

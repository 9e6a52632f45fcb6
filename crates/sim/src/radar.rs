//! The AWR1843 measurement model: what the mmw demo's point cloud looks like in a given world.
//!
//! The model follows the demo's processing chain instead of sprinkling noise on true wall points:
//!
//! 1. **Scene**: rays every [`RadarModel::ray_step_deg`] over ±[`RadarModel::ray_fov_deg`] from the antenna
//!    hit wall segments; each hit is a surface patch whose RCS is `σ⁰(incidence) × area`, the area being the
//!    ray's footprint times the height the elevation beam sees on that surface. Transmissive materials
//!    (plastic, drywall, cardboard, glass, wood) let the ray continue with their one-way loss counted twice
//!    (*returns through plastic from the wall behind*). Specular materials (metal, glass) also reflect the ray:
//!    the mirror path gives a **ghost** at the unfolded path length in the direction of the first leg, with the
//!    Doppler of a static point there (so ego-velocity gating cannot reject it), and a strong normal-incidence
//!    glint also returns a second-trip echo at twice its range (radar board ↔ plate). The floor under the
//!    low-mounted radar returns weak diffuse clutter at short range. People are opaque cylinders carrying a
//!    torso and two limbs with their own Doppler (micro-Doppler of the swing).
//! 2. **Radar cube**: each scatterer lands in a range bin (`round(r / rangeStep)`, nothing beyond the 80 % IF
//!    limit `maxRange`) and, by its radial velocity `v = −(v_radar · û)` (+ = moving away), in a Doppler bin
//!    with Hann-window leakage into its neighbours, **aliased** modulo `numDopplerBins`. Its complex amplitude
//!    (phase `4πr/λ` plus a fixed roughness phase of the surface spot) is added on the virtual antennas of the
//!    configured array (8 azimuth channels for 2 TX × 4 RX at λ/2; TX2 adds 4 channels λ/2 higher), so
//!    scatterers sharing a cell interfere (speckle) exactly as they would in the FFT output.
//! 3. **Static clutter removal** (`clutterRemoval 1`): the demo subtracts the mean over chirps, i.e. removes
//!    the zero-Doppler component: a scatterer at fractional Doppler bin `f` keeps `W(k−f) − D(f)·W(k)` in bin
//!    `k` (`D` the Dirichlet kernel). A robot standing still, or turning in place with the radar on a short
//!    lever arm, sees almost none of its static world.
//! 4. **Detection**: unit-variance complex noise per channel; the detection-matrix value is the channel-mean
//!    power; a cell is detected when its SNR exceeds both CFAR thresholds (range and Doppler `cfarCfg`) and,
//!    with peak grouping, it is a local maximum over its range and Doppler neighbours, so a wall yields at most
//!    one point per range-Doppler peak. False alarms from the noise floor follow `Pfa = exp(−T)` per cell.
//! 5. **Angle**: a 64-point FFT over the azimuth channels; the peak bin `k` gives `sin(az) = 2k/64`; a second
//!    peak ≥ `multiObjBeamForming` threshold gives a second point. At low SNR the noise moves the peak by
//!    bins, i.e. the azimuth is noisy on the order of the 14.5° resolution. With an elevation TX the
//!    elevation comes from the phase against the elevated channels; without, `z = 0` as in the demo.
//! 6. **Output** as the demo reports it (`AoAProcHWA_XYZestimation`): `range = k_r·rangeStep − rangeBias`
//!    (the `compRangeBiasAndRxChanPhase` bias: the board's bins sit that much beyond the true distance, so
//!    the reported range is the true one; a range clamped to 0 gives no point), `x = range·Wx` with
//!    `Wx = 2k/64`, `z = range·Wz` (0 without the elevation TX), `y = sqrt(range² − x² − z²)` (no point when
//!    it is not > 0, e.g. at `Wx = −1`), `velocity = k_d·dopplerStep` where, with `extendedMaxVelocity`, `k_d`
//!    is the aliased bin plus the strongest contributor's wrap among the firmware's `numTx` hypotheses, SNR
//!    and noise in dB (0.1 dB on the wire).
//!
//! With the elevation TX (3 TX) the returns have the heights of their surfaces: a wall's or a box's spot is
//! somewhere on the height band the elevation beam sees on it (fixed per world position), the floor's
//! clutter lies the mounting height below the radar, a person's torso at 1.1 m and limbs at 0.6 m; their
//! slant range and their Doppler (`v·cos el`) follow. With 2 TX the firmware still reports z = 0, and by
//! default the 2-D model puts every return at the radar's height; [`RadarModel::two_tx_elevation`] gives
//! them their heights too ([`TwoTxElevation`]), as every member of `sim::ensemble`'s family but the nominal
//! one does (with a drawn [`RadarModel::two_tx_bin_share`]).
//!
//! # Parameters and why
//!
//! | parameter | value | why |
//! |---|---|---|
//! | range step, max range, Doppler step, Doppler bins, frame period | from the `.cfg` ([`RadarConfig`]) | spec §6.1 formulas (thesis cfg: 0.039 m, 16.0 m, 0.143 m/s, 32 bins, 66.667 ms) |
//! | virtual array | 4 RX × azimuth TX (TX1, TX3) at λ/2; TX2 elevated | AWR1843BOOST antenna layout; 2 TX → 8 channels → 2/8 in sin(az) = 14.3° resolution at boresight (cfg header: 14.5°) |
//! | angle FFT | 64 bins, `sin(az) = 2k/64` | SDK 3.x AoA DPU (`numAngleBins = 64`, `Wx = 2k/N`) |
//! | `k_db` | 70 dB | SNR of a 1 m² target at 1 m on boresight with the thesis chirp (512 samples × 64 chirps): gives 30 dB for 1 m² at 10 m and 25–45 dB for a concrete wall at 1–3 m, inside the 9–62 dB the real captures report (spec §2, TLV 7) |
//! | processing gain | `+10·log10(samples·chirps / (512·64))` | coherent integration scales with the number of samples and chirps |
//! | azimuth pattern | two-way `30·log10(cos az)` | patch antennas: −5.7 dB at ±50°, the "usable ±50°" of the board |
//! | elevation pattern | two-way −6 dB at ±[`RadarModel::elevation_half_beam_deg`] = 20° | BOOST board elevation beam; with the radar 0.15 m above the floor the floor is inside the beam beyond ~0.4 m |
//! | specular glint | `reflectance·specular_fraction·10·exp(−(θ/lobe)²)` | flat smooth plates return far more at normal incidence than diffusely; the 10 dB factor keeps metal plates strong only near normal incidence |
//! | mirror path weight | `(reflectance·specular_fraction)²` two-way | one reflection out, one back (metal ≈ −0.4 dB, glass ≈ −13 dB, concrete ≈ −22 dB so ignored below −20 dB) |
//! | second-trip echo | −10 dB board reflection, at 2r | the radar's own board/radome re-reflects a strong plate echo (classic ghost inside metal boxes) |
//! | floor | σ⁰ = −40 dB at 15° grazing, ∝ sin ψ, 0.2–1.5 m | smooth indoor floor (tile, linoleum) at W band and grazing angles (use −30 dB for rough concrete); static, so it passes ego-velocity gating: the map must cope |
//! | CFAR threshold | `cfarCfg` thresholdScale: dB when ≤ 100, else SDK-2-style Q9 log2 units (`raw/512·6.02 dB`) | the thesis's 800 is 9.4 dB (1500 → 17.6, 2500 → 29.4 dB); 15 dB in SDK 3.x profiles |
//! | CFAR detector | CA/CAGO/CASO over the `cfarCfg` one-sided window beyond the guard cells, in range (non-cyclic) and Doppler (cyclic), averaged in dB like the demo's log-magnitude detection matrix, on the sparse cell powers (empty cells = noise, 0 dB) | strong walls mask weaker echoes in the next range bins, as in the demo; a cell must pass both |
//! | false alarms | `Pfa = exp(−T_lin)` per range-Doppler cell, uniform | exponential noise statistics of a square-law detector (≈ 2.7 per frame at 9.4 dB over 512×32 cells) |
//! | reported noise | 60 dB ± 1 | inside the 42–111 dB the captures show |
//! | person | −1 dBsm torso + 2 limbs at −8 dBsm with ±0.5·v swing, 0.2 m radius | pedestrian RCS at 77 GHz is −5…+5 dBsm; limbs give micro-Doppler |
//! | board and room variation | [`RadarModel`]'s `cfar_offset_db`, `diffuse_cos_exponent`, `grazing_reflection`, `mirror_gain_db`, `azimuth_bias_deg`, `channel_phase_error_deg`, `angle_noise_deg`, `range_noise_m`: neutral by default | sampled by [`crate::ensemble`] over the range real boards and rooms span (its table says why) |
//!
//! Everything is deterministic for a seed: the frame's RNG is seeded from `(seed, frame_number)` and the
//! roughness phase of a surface spot from `(seed, position)`.

use std::collections::BTreeMap;
use std::f64::consts::PI;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Exp1, Poisson, StandardNormal};

use crate::world::{Pose2, World, ray_segment};

const C_MPS: f64 = 3.0e8;
const ANGLE_BINS: usize = 64;
/// Highest SNR the simulated board reports, dB (receiver saturation; see `detect`).
const MAX_REPORTED_SNR_DB: f64 = 85.0;

/// Radar limits derived from a mmw-demo `.cfg` (spec §6.1).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct RadarConfig {
    /// metres per range bin (`c·fs / (2·S·numRangeBins)`)
    pub range_step_m: f64,
    /// range resolution `c / 2B`, metres
    pub range_resolution_m: f64,
    /// 80 % IF-bandwidth limit, metres
    pub max_range_m: f64,
    /// `pow2roundup(numAdcSamples)`
    pub num_range_bins: usize,
    /// m/s per Doppler bin
    pub doppler_step_mps: f64,
    /// Doppler FFT size
    pub num_doppler_bins: usize,
    /// number of TX antennas in the chirp sequence
    pub num_tx: usize,
    /// azimuth TX antennas (TX1, TX3) used
    pub num_tx_azimuth: usize,
    /// elevated TX2 used (3-D point cloud)
    pub elevation: bool,
    /// receive antennas enabled
    pub num_rx: usize,
    /// ADC samples per chirp
    pub num_adc_samples: usize,
    /// chirps per frame (all TX)
    pub num_chirps: usize,
    /// centre frequency, Hz
    pub fc_hz: f64,
    /// frame period, seconds
    pub frame_period_s: f64,
    /// CFAR threshold in range, dB
    pub cfar_range_threshold_db: f64,
    /// CFAR threshold in Doppler, dB
    pub cfar_doppler_threshold_db: f64,
    /// CFAR in range: (averaging mode 0 CA / 1 CAGO / 2 CASO, one-sided window, one-sided guard)
    pub cfar_range_window: (u8, usize, usize),
    /// CFAR in Doppler: (averaging mode, one-sided window, one-sided guard)
    pub cfar_doppler_window: (u8, usize, usize),
    /// peak grouping in range
    pub range_peak_grouping: bool,
    /// peak grouping in Doppler
    pub doppler_peak_grouping: bool,
    /// static clutter removal
    pub clutter_removal: bool,
    /// second angular peak threshold (`multiObjBeamForming`), if enabled
    pub multi_obj_threshold: Option<f64>,
    /// `aoaFovCfg` azimuth limits, degrees
    pub azimuth_fov_deg: (f64, f64),
    /// `aoaFovCfg` elevation limits, degrees
    pub elevation_fov_deg: (f64, f64),
    /// `cfarFovCfg` range gate, metres
    pub range_fov_m: (f64, f64),
    /// `cfarFovCfg` Doppler gate, m/s
    pub doppler_fov_mps: (f64, f64),
    /// `compRangeBiasAndRxChanPhase` range bias, m: the board's range bins sit this much beyond the true
    /// distance, and the firmware reports `rangeIdx × rangeStep − rangeBias` (clamped at 0)
    #[serde(default)]
    pub range_bias_m: f64,
    /// `extendedMaxVelocity`: the firmware picks one of `num_tx` Doppler hypotheses, so speeds up to
    /// `num_tx` times the unambiguous maximum are reported unaliased
    #[serde(default)]
    pub extended_max_velocity: bool,
}

/// A `.cfg` problem.
#[derive(Debug, thiserror::Error)]
pub enum CfgError {
    /// A line has too few or unparsable arguments.
    #[error("cfg line {line}: `{command}`: {message}")]
    Line {
        /// 1-based line
        line: usize,
        /// the command
        command: String,
        /// what is wrong
        message: String,
    },
    /// A required command is missing.
    #[error("cfg: missing `{0}`")]
    Missing(&'static str),
}

/// `cfarCfg` threshold to dB: SDK 3.x takes dB; values above 100 are SDK-2-style Q9 log2 units.
pub fn cfar_threshold_db(raw: f64) -> f64 {
    if raw > 100.0 {
        raw / 512.0 * 20.0 * 2f64.log10()
    } else {
        raw
    }
}

impl RadarConfig {
    /// The thesis configuration (`../shared/fixtures/thesis/1843_3d.cfg`).
    pub fn thesis() -> RadarConfig {
        RadarConfig::from_cfg_str(THESIS_CFG).unwrap_or_else(|_| unreachable_thesis())
    }

    /// Derive the limits from `.cfg` text (spec §6.1). Unknown commands are ignored here (the CLI
    /// emulator judges them); the commands the model needs must be present.
    pub fn from_cfg_str(text: &str) -> Result<RadarConfig, CfgError> {
        let mut profile: Option<Vec<f64>> = None;
        let mut chirps: Vec<Vec<f64>> = Vec::new();
        let mut frame: Option<Vec<f64>> = None;
        let mut channel: Option<Vec<f64>> = None;
        let mut cfar = [None::<Vec<f64>>, None];
        let mut clutter = false;
        let mut multi: Option<f64> = None;
        let mut aoa = (-90.0, 90.0, -90.0, 90.0);
        let mut rfov: Option<(f64, f64)> = None;
        let mut dfov: Option<(f64, f64)> = None;
        let mut range_bias_m = 0.0;
        let mut extended_max_velocity = false;
        for (i, raw) in text.lines().enumerate() {
            let line = raw.trim();
            if line.is_empty() || line.starts_with('%') {
                continue;
            }
            let mut toks = line.split_whitespace();
            let cmd = toks.next().unwrap_or("");
            let args: Result<Vec<f64>, _> = toks.map(|t| t.parse::<f64>()).collect();
            let err = |message: String| CfgError::Line {
                line: i + 1,
                command: cmd.to_string(),
                message,
            };
            let need = |n: usize| -> Result<Vec<f64>, CfgError> {
                let a = args.clone().map_err(|e| err(format!("bad number: {e}")))?;
                if a.len() < n {
                    Err(err(format!("needs {n} arguments, got {}", a.len())))
                } else {
                    Ok(a)
                }
            };
            match cmd {
                "profileCfg" => profile = Some(need(14)?),
                "chirpCfg" => chirps.push(need(8)?),
                "frameCfg" => frame = Some(need(7)?),
                "channelCfg" => channel = Some(need(3)?),
                "cfarCfg" => {
                    let a = need(9)?;
                    let dir = if a[1] == 0.0 { 0 } else { 1 };
                    cfar[dir] = Some(a);
                }
                "clutterRemoval" => clutter = need(2)?[1] != 0.0,
                "multiObjBeamForming" => {
                    let a = need(3)?;
                    multi = if a[1] != 0.0 { Some(a[2]) } else { None };
                }
                "aoaFovCfg" => {
                    let a = need(5)?;
                    aoa = (a[1], a[2], a[3], a[4]);
                }
                "compRangeBiasAndRxChanPhase" => range_bias_m = need(1)?[0],
                "extendedMaxVelocity" => extended_max_velocity = need(2)?[1] != 0.0,
                "cfarFovCfg" => {
                    let a = need(4)?;
                    if a[1] == 0.0 {
                        rfov = Some((a[2], a[3]));
                    } else {
                        dfov = Some((a[2], a[3]));
                    }
                }
                _ => {}
            }
        }
        let p = profile.ok_or(CfgError::Missing("profileCfg"))?;
        let f = frame.ok_or(CfgError::Missing("frameCfg"))?;
        let ch = channel.ok_or(CfgError::Missing("channelCfg"))?;
        if chirps.is_empty() {
            return Err(CfgError::Missing("chirpCfg"));
        }
        let (start_idx, end_idx) = (f[0] as i64, f[1] as i64);
        let mut tx_mask = 0u32;
        for c in &chirps {
            let (s, e) = (c[0] as i64, c[1] as i64);
            if e >= start_idx && s <= end_idx {
                tx_mask |= c[7] as u32;
            }
        }
        tx_mask &= ch[1] as u32;
        let num_tx = (tx_mask.count_ones() as usize).max(1);
        let num_tx_azimuth = ((tx_mask & 0b101).count_ones() as usize).max(1);
        let elevation = tx_mask & 0b010 != 0;
        let num_rx = ((ch[0] as u32) & 0xF).count_ones().max(1) as usize;
        let num_chirps = ((end_idx - start_idx + 1).max(1) as usize) * (f[2].max(1.0) as usize);
        let samples = p[9].max(1.0) as usize;
        let num_range_bins = samples.next_power_of_two();
        let per_tx = (num_chirps / num_tx).max(1);
        let num_doppler_bins = if per_tx <= 4 {
            8
        } else {
            per_tx.next_power_of_two()
        };
        let slope_hz_s = p[7] * 1e12;
        let fs = p[10] * 1e3;
        let tc_s = (p[2] + p[4]) * 1e-6;
        if slope_hz_s <= 0.0 || fs <= 0.0 || tc_s <= 0.0 {
            return Err(CfgError::Line {
                line: 0,
                command: "profileCfg".into(),
                message: "slope, sample rate and chirp time must be positive".into(),
            });
        }
        let bw = slope_hz_s * samples as f64 / fs;
        let fc_hz = p[1] * 1e9 + bw / 2.0 + p[3] * 1e-6 * slope_hz_s;
        // The grids the firmware reports on (range from the front end's truncated slope, Doppler from the
        // demo's formula): awr1843's integrity check drops frames whose points are off them, so the
        // simulated board must use exactly the real board's numbers.
        let firmware = awr1843::cfg::parse(text).ok().and_then(|c| c.params().ok());
        let range_step_m = match &firmware {
            Some(fp) => awr1843::Quantisation::from_params(fp).range_step_m,
            None => C_MPS * fs / (2.0 * slope_hz_s * num_range_bins as f64),
        };
        let range_resolution_m = C_MPS * fs / (2.0 * slope_hz_s * samples as f64);
        let max_range_m = 0.8 * fs * C_MPS / (2.0 * slope_hz_s);
        let doppler_step_mps = match &firmware {
            Some(fp) => fp.velocity_resolution_mps,
            None => C_MPS / (2.0 * num_doppler_bins as f64 * num_tx as f64 * fc_hz * tc_s),
        };
        let vmax = doppler_step_mps * num_doppler_bins as f64 / 2.0;
        let cfar_db = |c: &Option<Vec<f64>>| c.as_ref().map(|a| cfar_threshold_db(a[7])).unwrap_or(15.0);
        let grouping = |c: &Option<Vec<f64>>| c.as_ref().map(|a| a[8] != 0.0).unwrap_or(true);
        let window = |c: &Option<Vec<f64>>| {
            c.as_ref()
                .map(|a| {
                    (
                        a[2].clamp(0.0, 2.0) as u8,
                        a[3].clamp(1.0, 64.0) as usize,
                        a[4].clamp(0.0, 64.0) as usize,
                    )
                })
                .unwrap_or((0, 8, 4))
        };
        Ok(RadarConfig {
            range_step_m,
            range_resolution_m,
            max_range_m,
            num_range_bins,
            doppler_step_mps,
            num_doppler_bins,
            num_tx,
            num_tx_azimuth,
            elevation,
            num_rx,
            num_adc_samples: samples,
            num_chirps,
            fc_hz,
            frame_period_s: f[4] * 1e-3,
            cfar_range_threshold_db: cfar_db(&cfar[0]),
            cfar_doppler_threshold_db: cfar_db(&cfar[1]),
            cfar_range_window: window(&cfar[0]),
            cfar_doppler_window: window(&cfar[1]),
            range_peak_grouping: grouping(&cfar[0]),
            doppler_peak_grouping: grouping(&cfar[1]),
            clutter_removal: clutter,
            multi_obj_threshold: multi,
            azimuth_fov_deg: (aoa.0, aoa.1),
            elevation_fov_deg: (aoa.2, aoa.3),
            range_fov_m: rfov.unwrap_or((0.0, max_range_m)),
            doppler_fov_mps: dfov.unwrap_or((-vmax, vmax)),
            range_bias_m: if range_bias_m.is_finite() {
                range_bias_m
            } else {
                0.0
            },
            extended_max_velocity,
        })
    }

    /// Maximum unambiguous radial speed, m/s.
    pub fn max_velocity_mps(&self) -> f64 {
        self.doppler_step_mps * self.num_doppler_bins as f64 / 2.0
    }

    /// Largest |radial speed| the firmware reports, m/s: [`RadarConfig::max_velocity_mps`], times `num_tx`
    /// with `extendedMaxVelocity`.
    pub fn max_reported_velocity_mps(&self) -> f64 {
        let hypotheses = if self.extended_max_velocity {
            self.num_tx.max(1)
        } else {
            1
        };
        self.max_velocity_mps() * hypotheses as f64
    }

    /// The Doppler hypotheses (multiples of `num_doppler_bins` added to the aliased index `kb`) the AoA DPU
    /// chooses from with `extendedMaxVelocity` (`AoAProcHWA_angleEstimationAzimElev`): `wrapStart =
    /// −⌊numTx/2⌋`, plus one for an even `numTx` and a negative index; `numTx` hypotheses from there.
    fn doppler_wraps(&self, kb: i64) -> std::ops::RangeInclusive<i64> {
        if !self.extended_max_velocity {
            return 0..=0;
        }
        let n = self.num_tx.max(1) as i64;
        let mut start = -(n / 2);
        if n % 2 == 0 && kb < 0 {
            start += 1;
        }
        start..=start + n - 1
    }

    /// Wavelength at the centre frequency, metres.
    pub fn wavelength_m(&self) -> f64 {
        C_MPS / self.fc_hz
    }
}

fn unreachable_thesis() -> RadarConfig {
    // The embedded thesis cfg is a compile-time constant that the tests parse; this fallback only exists
    // so that no panic path remains.
    RadarConfig {
        range_step_m: 0.039,
        range_resolution_m: 0.039,
        max_range_m: 16.0,
        num_range_bins: 512,
        doppler_step_mps: 0.143,
        num_doppler_bins: 32,
        num_tx: 2,
        num_tx_azimuth: 2,
        elevation: false,
        num_rx: 4,
        num_adc_samples: 512,
        num_chirps: 64,
        fc_hz: 79.06e9,
        frame_period_s: 0.066667,
        cfar_range_threshold_db: 9.4,
        cfar_doppler_threshold_db: 9.4,
        cfar_range_window: (0, 8, 4),
        cfar_doppler_window: (0, 8, 4),
        range_peak_grouping: true,
        doppler_peak_grouping: true,
        clutter_removal: true,
        multi_obj_threshold: Some(0.5),
        azimuth_fov_deg: (-90.0, 90.0),
        elevation_fov_deg: (-90.0, 90.0),
        range_fov_m: (0.0, 15.99),
        doppler_fov_mps: (-2.35, 2.35),
        range_bias_m: 0.0,
        extended_max_velocity: false,
    }
}

/// The thesis's `.cfg` (`../shared/fixtures/thesis/1843_3d.cfg`, commands only).
pub const THESIS_CFG: &str = "sensorStop
flushCfg
dfeDataOutputMode 1
channelCfg 15 5 0
adcCfg 2 1
adcbufCfg -1 0 1 1 1
profileCfg 0 77 7 7 200 0 0 20 1 512 2666 0 0 30
chirpCfg 0 0 0 0 0 0 0 1
chirpCfg 1 1 0 0 0 0 0 4
frameCfg 0 1 32 0 66.667 1 0
lowPower 0 0
guiMonitor -1 1 1 0 0 0 1
cfarCfg -1 0 0 8 4 4 0 800 1
cfarCfg -1 1 0 8 4 4 1 800 1
multiObjBeamForming -1 1 0.5
clutterRemoval -1 1
calibDcRangeSig -1 0 -5 8 256
compRangeBiasAndRxChanPhase 0.0 1 0 1 0 1 0 1 0 1 0 1 0 1 0 1 0 1 0 1 0 1 0
measureRangeBiasAndRxChanPhase 0 1.5 0.2
aoaFovCfg -1 -90 90 -90 90
cfarFovCfg -1 0 0 15.99
cfarFovCfg -1 1 -2.35 2.35
sensorStart
";

/// Where a board without the elevation antenna (2 TX) sees a return from above or below its own height.
///
/// Its firmware reports `z = 0` and `y = sqrt(range² − x²)` whatever the height; the physics does not
/// change with the antenna: the slant range is longer than the horizontal distance, and the angle FFT's
/// `Wx` and the Doppler both carry `cos(elevation)`. Every number before issue 19's session 19 was made
/// with [`TwoTxElevation::Flat`], which leaves that out.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TwoTxElevation {
    /// Every return at the radar's height: slant range = horizontal distance, no `cos(elevation)`.
    #[default]
    Flat,
    /// At the spot's height on the band the elevation beam sees, as with the elevation antenna (but
    /// `z = 0`). An upper bound: it puts a whole spot's power at one height, so a spot high on a wall lands
    /// in a range bin beyond the wall at full strength.
    Band,
    /// As `Band`, with the height limited to the part of the band that shares the nearest range bin with
    /// the radar's height (`|dz| <= sqrt(2·t·s·Δr)` at horizontal distance `t`, `s` =
    /// [`RadarModel::two_tx_bin_share`]), where most of a wall's echo in that direction is: closer to what
    /// peak grouping keeps of an extended wall.
    NearestBin,
}

fn one() -> f64 {
    1.0
}

/// Tunable physics of the model (the table in the module docs).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct RadarModel {
    /// Where a 2-TX board sees a return off its own height (no effect with the elevation antenna, which
    /// always has the full geometry). Default [`TwoTxElevation::Flat`].
    #[serde(default)]
    pub two_tx_elevation: TwoTxElevation,
    /// With [`TwoTxElevation::NearestBin`], the share of the nearest range bin the heights span, 0..1: the
    /// slant range reads long by at most this many bins (0 = a smooth wall whose echo comes from the radar's
    /// height alone, as `Flat`; 1 = a rough wall's whole first bin). Default 1.
    #[serde(default = "one")]
    pub two_tx_bin_share: f64,
    /// SNR of 1 m² at 1 m on boresight for the reference chirp, dB.
    pub k_db: f64,
    /// Ray spacing, degrees.
    pub ray_step_deg: f64,
    /// Rays are cast over ±this, degrees (the antenna pattern does the rest).
    pub ray_fov_deg: f64,
    /// Elevation half beam (two-way −6 dB), degrees.
    pub elevation_half_beam_deg: f64,
    /// Glint gain of a smooth surface at normal incidence (linear).
    pub glint_gain: f64,
    /// Floor σ⁰ at 15° grazing, dB; `None` disables floor clutter.
    pub floor_sigma0_db: Option<f64>,
    /// Floor clutter range interval, metres.
    pub floor_range_m: (f64, f64),
    /// Mirror paths weaker than this (two-way, dB) are not traced.
    pub min_mirror_db: f64,
    /// Second-trip echo loss (radar board reflection), dB; `None` disables.
    pub second_trip_db: Option<f64>,
    /// Scale on the false-alarm rate `exp(−T)` per cell (0 disables).
    pub false_alarm_scale: f64,
    /// Reported noise level, dB.
    pub noise_db: f64,
    /// At most this many points per frame (the demo's output limit).
    pub max_points: usize,
    /// Offset added to both `cfarCfg` thresholds, dB (a board whose detector is more or less sensitive
    /// than the `.cfg` says: log-magnitude approximation, noise-floor estimate).
    pub cfar_offset_db: f64,
    /// Exponent of the diffuse backscatter's incidence dependence `σ⁰·cos^n(θ)` (2 = the module table).
    pub diffuse_cos_exponent: f64,
    /// Share (0..1) of the way the specular weight `|Γ|²·specular` rises to 1 at grazing incidence, as
    /// `w + (1 − w)·g·(1 − cos θ)²` (Fresnel reflection and the Rayleigh roughness criterion both tend to
    /// total reflection at grazing incidence); 0 = the weight is the same at every incidence.
    pub grazing_reflection: f64,
    /// Gain on every mirror path (multipath image strength), dB.
    pub mirror_gain_db: f64,
    /// Boresight error of the whole array (calibration, mount), degrees, + right.
    pub azimuth_bias_deg: f64,
    /// Phase error of each virtual channel (RX/TX mismatch left after calibration), degrees; empty = none.
    /// It biases each target's angle by an amount that depends on the angle.
    pub channel_phase_error_deg: Vec<f64>,
    /// Per-target, per-frame azimuth jitter (1 σ), degrees.
    pub angle_noise_deg: f64,
    /// Per-target, per-frame range jitter before the range bin (1 σ), metres.
    pub range_noise_m: f64,
}

impl Default for RadarModel {
    fn default() -> Self {
        RadarModel {
            two_tx_elevation: TwoTxElevation::Flat,
            two_tx_bin_share: 1.0,
            k_db: 70.0,
            ray_step_deg: 0.25,
            ray_fov_deg: 75.0,
            elevation_half_beam_deg: 20.0,
            glint_gain: 10.0,
            floor_sigma0_db: Some(-40.0),
            floor_range_m: (0.2, 1.5),
            min_mirror_db: -20.0,
            second_trip_db: Some(-10.0),
            false_alarm_scale: 1.0,
            noise_db: 60.0,
            max_points: 500,
            cfar_offset_db: 0.0,
            diffuse_cos_exponent: 2.0,
            grazing_reflection: 0.0,
            mirror_gain_db: 0.0,
            azimuth_bias_deg: 0.0,
            channel_phase_error_deg: Vec::new(),
            angle_noise_deg: 0.0,
            range_noise_m: 0.0,
        }
    }
}

/// Where a simulated point came from (for tests and diagnostics; not on the wire).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, serde::Serialize, serde::Deserialize)]
pub enum Source {
    /// A wall or obstacle seen directly (possibly through other surfaces).
    Surface,
    /// A wall seen via a mirror reflection (multipath ghost).
    Mirror,
    /// Second-trip echo between the radar board and a plate.
    SecondTrip,
    /// Floor clutter.
    Floor,
    /// A walking person.
    Person,
    /// A noise false alarm.
    FalseAlarm,
}

/// One simulated detection in the TI sensor frame (x right, y boresight, z up; + Doppler = away).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SimDetection {
    /// metres, right of boresight
    pub x_m: f64,
    /// metres, along boresight
    pub y_m: f64,
    /// metres, up
    pub z_m: f64,
    /// radial velocity, m/s, + away (quantised to the Doppler step)
    pub doppler_mps: f64,
    /// dB
    pub snr_db: f64,
    /// dB
    pub noise_db: f64,
    /// metres (quantised to the range step)
    pub range_m: f64,
    /// `atan2(x, y)`, radians, + right
    pub azimuth_rad: f64,
    /// radians, + up
    pub elevation_rad: f64,
    /// strongest contributor of the cell
    pub source: Source,
}

/// The radar's kinematic state for one frame.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct RadarState {
    /// antenna pose in the world frame (yaw = boresight direction)
    pub pose: Pose2,
    /// antenna velocity in the world frame, m/s
    pub velocity_mps: [f64; 2],
    /// antenna height above the floor, metres
    pub height_m: f64,
    /// time, seconds (people positions)
    pub t_s: f64,
}

#[derive(Clone, Copy, Default, Debug)]
struct Cx {
    re: f64,
    im: f64,
}

impl Cx {
    fn from_polar(r: f64, th: f64) -> Cx {
        Cx {
            re: r * th.cos(),
            im: r * th.sin(),
        }
    }
    fn norm2(self) -> f64 {
        self.re * self.re + self.im * self.im
    }
}

struct Scatterer {
    range_m: f64,
    az_rad: f64,
    el_rad: f64,
    radial_mps: f64,
    snr_db: f64,
    phase: f64,
    source: Source,
}

struct Cell {
    ant: Vec<Cx>,
    strongest: (f64, Source),
    /// Doppler wraps (multiples of `numDopplerBins`) of the strongest contributor: what
    /// `extendedMaxVelocity`'s hypothesis test recovers.
    wraps: i64,
}

/// The radar simulator: a configuration, the model parameters and a seed.
#[derive(Debug, Clone)]
pub struct RadarSim {
    /// limits from the `.cfg`
    pub config: RadarConfig,
    /// physics
    pub model: RadarModel,
    /// seed
    pub seed: u64,
}

/// The splitmix64 finaliser: a well-mixed hash of `z` (deterministic per-position draws, member seeds).
pub(crate) fn mix64(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// Hann-window spectral amplitude at `d` bins from the tone.
fn hann_kernel(d: f64) -> f64 {
    let d = d.abs();
    if d < 1e-9 {
        return 1.0;
    }
    if (d - 1.0).abs() < 1e-6 {
        return 0.5;
    }
    if d >= 2.0 {
        return 0.0;
    }
    ((PI * d).sin() / (PI * d) / (1.0 - d * d)).abs()
}

/// Dirichlet kernel (normalised mean of the slow-time tone) at fractional bin `f` for `n` chirps.
fn dirichlet(f: f64, n: usize) -> f64 {
    let n = n.max(1) as f64;
    let den = n * (PI * f / n).sin();
    if den.abs() < 1e-12 {
        1.0
    } else {
        ((PI * f).sin() / den).abs()
    }
}

impl RadarSim {
    /// A simulator for `config` with the default model.
    pub fn new(config: RadarConfig, seed: u64) -> RadarSim {
        RadarSim {
            config,
            model: RadarModel::default(),
            seed,
        }
    }

    fn antenna_layout(&self) -> Vec<(f64, f64)> {
        // (azimuth position, elevation position) in half wavelengths.
        let mut v = Vec::new();
        let naz = self.config.num_tx_azimuth * self.config.num_rx;
        for n in 0..naz {
            v.push((n as f64, 0.0));
        }
        if self.config.elevation {
            for n in 0..self.config.num_rx {
                v.push(((n + 2) as f64, 1.0));
            }
        }
        v
    }

    fn processing_gain_db(&self) -> f64 {
        10.0 * ((self.config.num_adc_samples * self.config.num_chirps) as f64 / (512.0 * 64.0)).log10()
    }

    fn roughness_phase(&self, p: [f64; 2]) -> f64 {
        let qx = (p[0] * 100.0).round() as i64 as u64;
        let qy = (p[1] * 100.0).round() as i64 as u64;
        let h = mix64(self.seed ^ mix64(qx ^ mix64(qy.wrapping_add(0x5151))));
        (h >> 11) as f64 / (1u64 << 53) as f64 * 2.0 * PI
    }

    /// Where on a surface's visible height band a spot returns from, 0..1, fixed per world position.
    fn height_fraction(&self, p: [f64; 2]) -> f64 {
        let qx = (p[0] * 100.0).round() as i64 as u64;
        let qy = (p[1] * 100.0).round() as i64 as u64;
        let h = mix64(self.seed ^ 0xE1E7 ^ mix64(qy ^ mix64(qx.wrapping_add(0x7A7A))));
        (h >> 11) as f64 / (1u64 << 53) as f64
    }

    /// Elevation and slant range of a return at horizontal distance `t` and height `h_m` above the floor,
    /// with the radar `h_r` above it: with the elevation antenna always, with 2 TX as
    /// [`RadarModel::two_tx_elevation`] says (`Flat`: the 2-D model's `(0, t)`).
    fn elevated(&self, t: f64, h_m: f64, h_r: f64) -> (f64, f64) {
        let dz = h_m - h_r;
        let dz = match (self.config.elevation, self.model.two_tx_elevation) {
            (true, _) | (false, TwoTxElevation::Band) => dz,
            (false, TwoTxElevation::Flat) => return (0.0, t),
            (false, TwoTxElevation::NearestBin) => {
                let share = self.model.two_tx_bin_share.clamp(0.0, 1.0);
                let b = (2.0 * t.max(0.0) * share * self.config.range_resolution_m).sqrt();
                dz.clamp(-b, b)
            }
        };
        (dz.atan2(t), t.hypot(dz))
    }

    /// Incidence dependence of the diffuse backscatter (`cos^n θ`).
    fn diffuse_incidence(&self, cos_inc: f64) -> f64 {
        let n = self.model.diffuse_cos_exponent;
        if n == 2.0 {
            cos_inc * cos_inc
        } else {
            cos_inc.powf(n)
        }
    }

    /// Specular (mirror) weight `|Γ|²·specular` at incidence `acos(cos_inc)`.
    fn specular_weight(&self, w: f64, cos_inc: f64) -> f64 {
        let g = self.model.grazing_reflection.clamp(0.0, 1.0);
        if g <= 0.0 {
            w
        } else {
            let f = (1.0 - cos_inc).powi(2);
            (w + (1.0 - w).max(0.0) * g * f).min(1.0)
        }
    }

    /// Two-way antenna gain, dB, at azimuth/elevation.
    fn pattern_db(&self, az: f64, el: f64) -> f64 {
        let c = az.cos().max(0.05);
        let e = el.to_degrees() / self.model.elevation_half_beam_deg;
        30.0 * c.log10() - 6.0 * e * e
    }

    /// Simulate one frame: the detections the demo would report.
    pub fn frame(&self, world: &World, state: &RadarState, frame_number: u32) -> Vec<SimDetection> {
        let mut rng = ChaCha8Rng::seed_from_u64(mix64(self.seed ^ mix64(frame_number as u64 + 1)));
        let scatterers = self.scene(world, state, &mut rng);
        self.detect(&scatterers, &mut rng)
    }

    fn scene(&self, world: &World, st: &RadarState, rng: &mut ChaCha8Rng) -> Vec<Scatterer> {
        let m = &self.model;
        let cfg = &self.config;
        let lambda = cfg.wavelength_m();
        let gain0 = m.k_db + self.processing_gain_db();
        let max_r = cfg.max_range_m.min(cfg.range_fov_m.1);
        let origin = [st.pose.x_m, st.pose.y_m];
        let v = st.velocity_mps;
        let people: Vec<([f64; 2], [f64; 2], f64, f64)> = world
            .people
            .iter()
            .map(|p| {
                let (pos, vel) = p.state_at(st.t_s);
                (pos, vel, p.radius_m, p.rcs_dbsm)
            })
            .collect();
        let mut out = Vec::new();
        let step = m.ray_step_deg.to_radians().max(1e-4);
        let n_rays = (2.0 * m.ray_fov_deg.to_radians() / step).round() as i64;
        let h_r = st.height_m;
        let tan_el = m.elevation_half_beam_deg.to_radians().tan();
        for i in 0..=n_rays {
            let az = -m.ray_fov_deg.to_radians() + i as f64 * step;
            let th = st.pose.yaw_rad - az; // azimuth is positive to the right
            let d = [th.cos(), th.sin()];
            let radial = -(v[0] * d[0] + v[1] * d[1]);
            let pat = self.pattern_db(az, 0.0);
            // Person occlusion along this ray.
            let person_t = people
                .iter()
                .filter_map(|(c, _, r, _)| ray_circle(origin, d, *c, *r))
                .fold(f64::INFINITY, f64::min);
            // All surface hits along the ray, nearest first.
            let mut hits: Vec<(f64, usize)> = world
                .segments
                .iter()
                .enumerate()
                .filter_map(|(k, s)| ray_segment(origin, d, s).map(|t| (t, k)))
                .filter(|(t, _)| *t < max_r && *t < person_t)
                .collect();
            hits.sort_by(|a, b| a.0.total_cmp(&b.0));
            let mut loss_db = 0.0;
            for (t, k) in hits {
                let Some(seg) = world.segments.get(k) else {
                    continue;
                };
                let mat = world.material_of(seg);
                let e = [seg.b_m[0] - seg.a_m[0], seg.b_m[1] - seg.a_m[1]];
                let el = e[0].hypot(e[1]).max(1e-12);
                let nrm = [-e[1] / el, e[0] / el];
                let cos_inc = (d[0] * nrm[0] + d[1] * nrm[1]).abs().clamp(0.0, 1.0);
                let inc = cos_inc.acos();
                let bottom = (h_r - t * tan_el).max(0.0);
                let top = (h_r + t * tan_el).min(seg.height_m);
                let h_eff = (top - bottom).max(0.0);
                let p = [origin[0] + t * d[0], origin[1] + t * d[1]];
                if h_eff > 0.0 {
                    let area = t * step / cos_inc.max(0.05) * h_eff;
                    let diffuse = 10f64.powf(mat.sigma0_db / 10.0) * self.diffuse_incidence(cos_inc);
                    let lobe = mat.specular_lobe_deg.to_radians().max(1e-3);
                    let glint = mat.reflectance
                        * mat.specular_fraction
                        * m.glint_gain
                        * (-(inc / lobe).powi(2)).exp();
                    let sigma = (diffuse + glint) * area;
                    let snr_db = gain0 + 10.0 * sigma.max(1e-30).log10() - 40.0 * t.log10() + pat + loss_db;
                    // With the elevation antenna: a spot somewhere on the height band the beam sees.
                    let (el_rad, range_m) = self.elevated(t, bottom + self.height_fraction(p) * h_eff, h_r);
                    out.push(Scatterer {
                        range_m,
                        az_rad: az,
                        el_rad,
                        // The horizontal motion seen along the elevated line of sight.
                        radial_mps: radial * el_rad.cos(),
                        snr_db,
                        phase: 4.0 * PI * t / lambda + self.roughness_phase(p),
                        source: Source::Surface,
                    });
                    // Second-trip echo of a strong glint.
                    if let Some(board_db) = m.second_trip_db
                        && glint > diffuse * 3.0
                        && 2.0 * t < max_r
                    {
                        let sigma_g = glint * area;
                        let snr2 = gain0 + 10.0 * sigma_g.max(1e-30).log10() - 40.0 * t.log10()
                            + pat
                            + loss_db
                            + board_db
                            - 40.0 * 2f64.log10()
                            + 10.0 * (mat.reflectance * mat.specular_fraction).max(1e-9).log10();
                        out.push(Scatterer {
                            range_m: 2.0 * t,
                            az_rad: az,
                            el_rad: 0.0,
                            radial_mps: 2.0 * radial,
                            snr_db: snr2,
                            phase: 8.0 * PI * t / lambda + self.roughness_phase([p[0] + 7.0, p[1]]),
                            source: Source::SecondTrip,
                        });
                    }
                }
                // Mirror path.
                let w = self.specular_weight(mat.reflectance * mat.specular_fraction, cos_inc);
                let mirror_db = 20.0 * w.max(1e-12).log10() + loss_db + m.mirror_gain_db;
                if mirror_db > m.min_mirror_db {
                    let dn = d[0] * nrm[0] + d[1] * nrm[1];
                    let r = [d[0] - 2.0 * dn * nrm[0], d[1] - 2.0 * dn * nrm[1]];
                    if let Some(s) = self.mirror_hit(world, p, r, k, max_r - t) {
                        let total = t + s.0;
                        let Some(seg2) = world.segments.get(s.1) else {
                            continue;
                        };
                        let mat2 = world.material_of(seg2);
                        let e2 = [seg2.b_m[0] - seg2.a_m[0], seg2.b_m[1] - seg2.a_m[1]];
                        let l2 = e2[0].hypot(e2[1]).max(1e-12);
                        let cos2 = ((r[0] * -e2[1] + r[1] * e2[0]) / l2).abs().clamp(0.0, 1.0);
                        let bottom = (h_r - total * tan_el).max(0.0);
                        let top =
                            (h_r + total * tan_el).min(seg2.height_m.min(seg.height_m + total * tan_el));
                        let h_eff = (top - bottom).max(0.0);
                        if h_eff > 0.0 {
                            let area = total * step / cos2.max(0.05) * h_eff;
                            let lobe2 = mat2.specular_lobe_deg.to_radians().max(1e-3);
                            let inc2 = cos2.acos();
                            let sig0 = 10f64.powf(mat2.sigma0_db / 10.0) * self.diffuse_incidence(cos2)
                                + mat2.reflectance
                                    * mat2.specular_fraction
                                    * m.glint_gain
                                    * (-(inc2 / lobe2).powi(2)).exp();
                            let snr_db = gain0 + 10.0 * (sig0 * area).max(1e-30).log10()
                                - 40.0 * total.log10()
                                + pat
                                + mirror_db;
                            let q = [p[0] + s.0 * r[0], p[1] + s.0 * r[1]];
                            out.push(Scatterer {
                                range_m: total,
                                az_rad: az,
                                el_rad: 0.0,
                                radial_mps: radial,
                                snr_db,
                                phase: 4.0 * PI * total / lambda + self.roughness_phase(q),
                                source: Source::Mirror,
                            });
                        }
                    }
                }
                loss_db += 2.0 * mat.transmission_db;
                if mat.is_opaque() || loss_db < -30.0 {
                    break;
                }
            }
            // Floor clutter along this ray up to the first opaque hit (approximation: up to the floor range).
            if let Some(f0) = m.floor_sigma0_db
                && i % 4 == 0
            {
                let (r0, r1) = m.floor_range_m;
                let dr = 0.1;
                let mut r = r0;
                while r < r1 {
                    let psi = (h_r / r).atan();
                    let el = -psi;
                    let sig0 = 10f64.powf(f0 / 10.0) * psi.sin() / 15f64.to_radians().sin();
                    let area = r * 4.0 * step * dr;
                    let snr_db = gain0 + 10.0 * (sig0 * area).max(1e-30).log10() - 40.0 * r.log10()
                        + self.pattern_db(az, el);
                    let p = [origin[0] + r * d[0], origin[1] + r * d[1]];
                    out.push(Scatterer {
                        range_m: (r * r + h_r * h_r).sqrt(),
                        az_rad: az,
                        el_rad: el,
                        radial_mps: radial * psi.cos(),
                        snr_db,
                        phase: 4.0 * PI * r / lambda + self.roughness_phase([p[0] + 101.0, p[1] - 37.0]),
                        source: Source::Floor,
                    });
                    r += dr;
                }
            }
        }
        // Discrete point features on the surfaces (joints, frames, edges), and segment end points.
        for (k, seg) in world.segments.iter().enumerate() {
            let mat = world.material_of(seg);
            if mat.feature_spacing_m <= 0.0 {
                continue;
            }
            let len = seg.length_m();
            let n = (len / mat.feature_spacing_m).ceil().max(1.0) as usize;
            let mut pts: Vec<(f64, f64)> = Vec::with_capacity(n + 2);
            for i in 0..n {
                let h = mix64(self.seed ^ mix64((k as u64) << 32 | i as u64));
                let u1 = (h & 0xFFFF) as f64 / 65536.0;
                let u2 = ((h >> 16) & 0xFFFF) as f64 / 65536.0;
                let s = ((i as f64 + 0.5 + 0.8 * (u1 - 0.5)) * mat.feature_spacing_m).min(len);
                pts.push((s / len.max(1e-9), mat.feature_rcs_dbsm + 6.0 * (u2 - 0.5)));
            }
            pts.push((0.0, mat.feature_rcs_dbsm + 2.0));
            pts.push((1.0, mat.feature_rcs_dbsm + 2.0));
            for (f, rcs) in pts {
                let q = [
                    seg.a_m[0] + f * (seg.b_m[0] - seg.a_m[0]),
                    seg.a_m[1] + f * (seg.b_m[1] - seg.a_m[1]),
                ];
                let local = st.pose.inverse_apply(q);
                let t = local[0].hypot(local[1]);
                if t < 0.05 || t > max_r {
                    continue;
                }
                let az = (-local[1]).atan2(local[0]);
                if az.abs() > m.ray_fov_deg.to_radians() || h_r - t * tan_el > seg.height_m {
                    continue;
                }
                let f_bottom = (h_r - t * tan_el).max(0.0);
                let f_top = (h_r + t * tan_el).min(seg.height_m);
                let (f_el, f_range) = self.elevated(
                    t,
                    f_bottom + self.height_fraction([q[0] + 3.0, q[1]]) * (f_top - f_bottom).max(0.0),
                    h_r,
                );
                let d = [(q[0] - origin[0]) / t, (q[1] - origin[1]) / t];
                if people
                    .iter()
                    .any(|(c, _, r, _)| ray_circle(origin, d, *c, *r).is_some_and(|tp| tp < t))
                {
                    continue;
                }
                let mut loss_db = 0.0;
                let mut blocked = false;
                for (j, other) in world.segments.iter().enumerate() {
                    if j == k {
                        continue;
                    }
                    if let Some(to) = ray_segment(origin, d, other)
                        && to < t - 1e-3
                    {
                        let mo = world.material_of(other);
                        if mo.is_opaque() {
                            blocked = true;
                            break;
                        }
                        loss_db += 2.0 * mo.transmission_db;
                    }
                }
                if blocked || loss_db < -30.0 {
                    continue;
                }
                let snr_db = gain0 + rcs - 40.0 * t.log10() + self.pattern_db(az, 0.0) + loss_db;
                out.push(Scatterer {
                    range_m: f_range,
                    az_rad: az,
                    el_rad: f_el,
                    radial_mps: -(v[0] * d[0] + v[1] * d[1]) * f_el.cos(),
                    snr_db,
                    phase: 4.0 * PI * t / lambda + self.roughness_phase([q[0] - 13.0, q[1] + 29.0]),
                    source: Source::Surface,
                });
            }
        }
        // People: torso and two swinging limbs.
        for (pos, vel, _r, rcs) in &people {
            let local = st.pose.inverse_apply(*pos);
            let range = local[0].hypot(local[1]);
            if range < 0.1 || range > max_r {
                continue;
            }
            let az = (-local[1]).atan2(local[0]);
            if az.abs() > m.ray_fov_deg.to_radians() {
                continue;
            }
            let th = st.pose.yaw_rad - az;
            let u = [th.cos(), th.sin()];
            let radial = (vel[0] - v[0]) * u[0] + (vel[1] - v[1]) * u[1];
            let speed = vel[0].hypot(vel[1]);
            let swing = (2.0 * PI * 1.8 * st.t_s).sin();
            for (k, (drcs, extra)) in [(0.0, 0.0), (-7.0, 0.5 * swing), (-7.0, -0.5 * swing)]
                .iter()
                .enumerate()
            {
                let snr_db = gain0 + rcs + drcs - 40.0 * range.log10() + self.pattern_db(az, 0.0);
                // Torso at 1.1 m, limbs at 0.6 m above the floor.
                let (el_rad, range_m) = self.elevated(range, if k == 0 { 1.1 } else { 0.6 }, h_r);
                out.push(Scatterer {
                    range_m,
                    az_rad: az,
                    el_rad,
                    radial_mps: (radial + extra * speed * (u[0] * vel[0] + u[1] * vel[1]).signum())
                        * el_rad.cos(),
                    snr_db,
                    phase: rng.random::<f64>() * 2.0 * PI + k as f64,
                    source: Source::Person,
                });
            }
        }
        out
    }

    fn mirror_hit(
        &self,
        world: &World,
        p: [f64; 2],
        r: [f64; 2],
        skip: usize,
        max_t: f64,
    ) -> Option<(f64, usize)> {
        let o = [p[0] + r[0] * 1e-6, p[1] + r[1] * 1e-6];
        world
            .segments
            .iter()
            .enumerate()
            .filter(|(k, _)| *k != skip)
            .filter_map(|(k, s)| ray_segment(o, r, s).map(|t| (t, k)))
            .filter(|(t, _)| *t < max_t)
            .min_by(|a, b| a.0.total_cmp(&b.0))
    }

    /// What a perfect per-angle calibration of this board would say (developer tools): for each azimuth bin
    /// the angle FFT can report (`Wx = 2k/64`, `k` from -31 to 31), the mean true `sin(azimuth)` of a lone
    /// point target that the board reports in that bin, over true azimuths spread evenly from -80° to 80°
    /// and the model's per-target angle jitter (the boresight bias and the channel phase errors included).
    /// Pairs `(reported Wx, mean true sin az)`, bins nothing lands in left out. Deterministic.
    pub fn azimuth_bin_truth(&self) -> Vec<(f64, f64)> {
        let m = &self.model;
        let layout = self.antenna_layout();
        let naz = (self.config.num_tx_azimuth * self.config.num_rx).min(layout.len());
        let mut rng = ChaCha8Rng::seed_from_u64(mix64(self.seed ^ 0xA21B_1A5E));
        let mut sums = vec![(0.0f64, 0usize); ANGLE_BINS];
        let steps = 3200;
        let draws = if m.angle_noise_deg > 0.0 { 8 } else { 1 };
        for i in 0..=steps {
            let true_az = (-80.0 + 160.0 * i as f64 / steps as f64).to_radians();
            for _ in 0..draws {
                let n: f64 = if m.angle_noise_deg > 0.0 {
                    rng.sample(StandardNormal)
                } else {
                    0.0
                };
                let az = true_az + m.azimuth_bias_deg.to_radians() + m.angle_noise_deg.to_radians() * n;
                let su = az.sin();
                let ant = channel_phasors(m, &layout[..naz], su, 0.0, 0.0);
                let pk = argmax(&angle_spectrum(&ant));
                let e = &mut sums[pk];
                e.0 += true_az.sin();
                e.1 += 1;
            }
        }
        (0..ANGLE_BINS)
            .filter_map(|pk| {
                let (sum, n) = sums[pk];
                let k = if pk >= ANGLE_BINS / 2 {
                    pk as i64 - ANGLE_BINS as i64
                } else {
                    pk as i64
                };
                (n > 0 && k > -(ANGLE_BINS as i64) / 2)
                    .then(|| (2.0 * k as f64 / ANGLE_BINS as f64, sum / n as f64))
            })
            .collect()
    }

    fn detect(&self, scat: &[Scatterer], rng: &mut ChaCha8Rng) -> Vec<SimDetection> {
        let cfg = &self.config;
        let m = &self.model;
        let layout = self.antenna_layout();
        let n_ant = layout.len();
        let nd = cfg.num_doppler_bins as i64;
        let nd_chirps = (cfg.num_chirps / cfg.num_tx.max(1)).max(1);
        let mut cells: BTreeMap<(i64, i64), Cell> = BTreeMap::new();
        let r_lo = cfg.range_fov_m.0.max(0.0);
        let r_hi = cfg.range_fov_m.1.min(cfg.max_range_m);
        let bias_rad = m.azimuth_bias_deg.to_radians();
        for s in scat {
            if s.range_m > r_hi || s.range_m < r_lo || s.snr_db < -30.0 {
                continue;
            }
            let range_m = if m.range_noise_m > 0.0 {
                let n: f64 = rng.sample(StandardNormal);
                s.range_m + m.range_noise_m * n
            } else {
                s.range_m
            };
            let az_rad = if m.angle_noise_deg > 0.0 {
                let n: f64 = rng.sample(StandardNormal);
                s.az_rad + bias_rad + m.angle_noise_deg.to_radians() * n
            } else {
                s.az_rad + bias_rad
            };
            // The board's range bins sit `rangeBias` beyond the true distance.
            let rb = ((range_m + cfg.range_bias_m) / cfg.range_step_m).round() as i64;
            if rb < 1 || rb >= cfg.num_range_bins as i64 {
                continue;
            }
            // Doppler, aliased into [-N/2, N/2).
            let f_raw = s.radial_mps / cfg.doppler_step_mps;
            let f = (f_raw + nd as f64 / 2.0).rem_euclid(nd as f64) - nd as f64 / 2.0;
            let kb = f.round() as i64;
            let dc = if cfg.clutter_removal {
                dirichlet(f, nd_chirps)
            } else {
                0.0
            };
            let amp = 10f64.powf(s.snr_db / 20.0);
            let mut bins: Vec<i64> = vec![kb - 1, kb, kb + 1];
            if cfg.clutter_removal {
                bins.extend([-1, 0, 1]);
                bins.sort_unstable();
                bins.dedup();
            }
            let su = az_rad.sin() * s.el_rad.cos();
            let se = s.el_rad.sin();
            let steer = channel_phasors(m, &layout, su, se, s.phase);
            for k in bins {
                let mut d = (k as f64 - f).abs();
                d = d.min((d - nd as f64).abs());
                let mut w = hann_kernel(d);
                if cfg.clutter_removal {
                    let wk = hann_kernel(k as f64);
                    w = (w - dc * wk).abs();
                }
                if w < 0.02 {
                    continue;
                }
                let kw = (k + nd / 2).rem_euclid(nd) - nd / 2;
                let cell = cells.entry((rb, kw)).or_insert_with(|| Cell {
                    ant: vec![Cx::default(); n_ant],
                    strongest: (0.0, s.source),
                    wraps: 0,
                });
                let a = amp * w;
                if a > cell.strongest.0 {
                    cell.strongest = (a, s.source);
                    cell.wraps = ((f_raw - kw as f64) / nd as f64).round() as i64;
                }
                for (slot, c) in cell.ant.iter_mut().zip(&steer) {
                    slot.re += a * c.re;
                    slot.im += a * c.im;
                }
            }
        }
        // Noise and the detection-matrix value per cell.
        let mut power: BTreeMap<(i64, i64), f64> = BTreeMap::new();
        for (key, cell) in cells.iter_mut() {
            for slot in cell.ant.iter_mut() {
                let nr: f64 = rng.sample(StandardNormal);
                let ni: f64 = rng.sample(StandardNormal);
                slot.re += nr * std::f64::consts::FRAC_1_SQRT_2;
                slot.im += ni * std::f64::consts::FRAC_1_SQRT_2;
            }
            let p = cell.ant.iter().map(|c| c.norm2()).sum::<f64>() / n_ant.max(1) as f64;
            power.insert(*key, p);
        }
        let thr = 10f64
            .powf((cfg.cfar_range_threshold_db.max(cfg.cfar_doppler_threshold_db) + m.cfar_offset_db) / 10.0);
        let mut out = Vec::new();
        let noise_of = |k: &(i64, i64)| power.get(k).copied().unwrap_or(1.0);
        let wrap = |k: i64| (k + nd / 2).rem_euclid(nd) - nd / 2;
        let nr = cfg.num_range_bins as i64;
        // CFAR noise estimate (CA / CAGO / CASO) over one-sided windows beyond the guard cells, averaged in
        // the log domain as the demo does (its detection matrix is a sum of log2 magnitudes).
        let db = |p: f64| 10.0 * p.max(1e-12).log10();
        let estimate = |mode: u8, win: usize, guard: usize, at: &dyn Fn(i64) -> Option<f64>| -> f64 {
            let side = |sign: i64| {
                let v: Vec<f64> = (0..win as i64)
                    .filter_map(|j| at(sign * (guard as i64 + 1 + j)))
                    .collect();
                if v.is_empty() {
                    None
                } else {
                    Some(v.iter().sum::<f64>() / v.len() as f64)
                }
            };
            match (side(-1), side(1)) {
                (Some(l), Some(r)) => match mode {
                    1 => l.max(r),
                    2 => l.min(r),
                    _ => (l + r) / 2.0,
                },
                (Some(x), None) | (None, Some(x)) => x,
                (None, None) => 0.0,
            }
        };
        for (key, cell) in &cells {
            let p = noise_of(key);
            if p < thr {
                continue;
            }
            let p_db = db(p);
            let (rb, kb) = *key;
            let (mr, wr, gr) = cfg.cfar_range_window;
            let noise_r = estimate(mr, wr, gr, &|o| {
                let r = rb + o;
                if r < 0 || r >= nr {
                    None
                } else {
                    Some(db(noise_of(&(r, kb))))
                }
            });
            if p_db < cfg.cfar_range_threshold_db + m.cfar_offset_db + noise_r {
                continue;
            }
            let (md, wd, gd) = cfg.cfar_doppler_window;
            let noise_d = estimate(md, wd, gd, &|o| Some(db(noise_of(&(rb, wrap(kb + o))))));
            if p_db < cfg.cfar_doppler_threshold_db + m.cfar_offset_db + noise_d {
                continue;
            }
            if cfg.range_peak_grouping && (noise_of(&(rb - 1, kb)) > p || noise_of(&(rb + 1, kb)) > p) {
                continue;
            }
            if cfg.doppler_peak_grouping
                && (noise_of(&(rb, wrap(kb - 1))) > p || noise_of(&(rb, wrap(kb + 1))) > p)
            {
                continue;
            }
            let noise_est = 10f64.powf(noise_r.max(0.0) / 10.0);
            // As the AoA DPU reports it: `rangeIdx × rangeStep − rangeBias`, clamped at 0 (no point then).
            let range = (rb as f64 * cfg.range_step_m - cfg.range_bias_m).max(0.0);
            if range <= 0.0 {
                continue;
            }
            let vel = kb as f64 * cfg.doppler_step_mps;
            if vel < cfg.doppler_fov_mps.0 - 1e-9 || vel > cfg.doppler_fov_mps.1 + 1e-9 {
                continue;
            }
            // extendedMaxVelocity: the hypothesis whose Doppler compensation gives the strongest angle peak,
            // modelled as the strongest contributor's true wrap when it is one of the hypotheses (else the
            // nearest one: the firmware's choice is then wrong as well).
            let vel = {
                let wraps = cfg.doppler_wraps(kb);
                let w = cell.wraps.clamp(*wraps.start(), *wraps.end());
                (kb + w * nd) as f64 * cfg.doppler_step_mps
            };
            let naz = cfg.num_tx_azimuth * cfg.num_rx;
            let spectrum = angle_spectrum(&cell.ant[..naz.min(cell.ant.len())]);
            let mut peaks = vec![argmax(&spectrum)];
            if let Some(t) = cfg.multi_obj_threshold
                && let Some(second) = second_peak(&spectrum, peaks[0])
                && spectrum[second] >= t * spectrum[peaks[0]]
            {
                peaks.push(second);
            }
            for pk in peaks {
                let k = if pk >= ANGLE_BINS / 2 {
                    pk as i64 - ANGLE_BINS as i64
                } else {
                    pk as i64
                };
                let wx = 2.0 * k as f64 / ANGLE_BINS as f64;
                let wz = if cfg.elevation && cell.ant.len() > naz {
                    elevation_estimate(&cell.ant, naz, wx)
                } else {
                    0.0
                };
                let x = range * wx;
                let z = range * wz;
                let y2 = range * range - x * x - z * z;
                // The firmware needs `range² − x² − z² > 0` (so angle bin −32, Wx = −1, gives no point).
                if y2 <= 0.0 {
                    continue;
                }
                let y = y2.sqrt();
                let az = x.atan2(y);
                let el = z.atan2(x.hypot(y));
                let (a0, a1) = cfg.azimuth_fov_deg;
                let (e0, e1) = cfg.elevation_fov_deg;
                if az.to_degrees() < a0
                    || az.to_degrees() > a1
                    || el.to_degrees() < e0
                    || el.to_degrees() > e1
                {
                    continue;
                }
                out.push(SimDetection {
                    x_m: x,
                    y_m: y,
                    z_m: z,
                    doppler_mps: vel,
                    // A target this strong saturates the receive chain (the demo's CQRxSatMonitor case)
                    // before its SNR reaches the detection chain's ceiling; the real captures report
                    // up to 62 dB, awr1843's integrity check accepts up to 90 dB.
                    snr_db: (10.0 * (p / noise_est).log10()).min(MAX_REPORTED_SNR_DB),
                    noise_db: m.noise_db + 10.0 * noise_est.log10() + rng.random_range(-1.0..1.0),
                    range_m: range,
                    azimuth_rad: az,
                    elevation_rad: el,
                    source: cell.strongest.1,
                });
            }
        }
        // Noise false alarms in empty cells.
        let n_cells = (cfg.num_range_bins * cfg.num_doppler_bins) as f64;
        let lambda = n_cells * (-thr).exp() * m.false_alarm_scale;
        if lambda > 1e-9 {
            let n = Poisson::new(lambda).map(|p| p.sample(rng) as usize).unwrap_or(0);
            for _ in 0..n {
                let range = rng.random_range(r_lo.max(cfg.range_step_m)..r_hi.max(2.0 * cfg.range_step_m));
                let range = ((range + cfg.range_bias_m) / cfg.range_step_m).round() * cfg.range_step_m
                    - cfg.range_bias_m;
                let kb = rng.random_range(-nd / 2..nd / 2);
                let k = rng.random_range(-(ANGLE_BINS as i64) / 2..ANGLE_BINS as i64 / 2);
                let wx = 2.0 * k as f64 / ANGLE_BINS as f64;
                let x = range * wx;
                let y = (range * range - x * x).max(0.0).sqrt();
                let e: f64 = rng.sample(Exp1);
                let noise_db = m.noise_db + rng.random_range(-1.0..1.0);
                // No point where the firmware gives none: range clamped to 0, or Wx = −1 (y = 0).
                if range <= 0.0 || y <= 0.0 {
                    continue;
                }
                out.push(SimDetection {
                    x_m: x,
                    y_m: y,
                    z_m: 0.0,
                    doppler_mps: kb as f64 * cfg.doppler_step_mps,
                    snr_db: 10.0 * (thr + e).log10(),
                    noise_db,
                    range_m: range,
                    azimuth_rad: x.atan2(y),
                    elevation_rad: 0.0,
                    source: Source::FalseAlarm,
                });
            }
        }
        out.sort_by(|a, b| {
            a.range_m
                .total_cmp(&b.range_m)
                .then(a.doppler_mps.total_cmp(&b.doppler_mps))
        });
        out.truncate(m.max_points);
        out
    }
}

/// One target's unit phasor on each channel of `layout` (positions in half wavelengths): its phase, the
/// array's geometry at `su = sin(az)·cos(el)` and `se = sin(el)`, and the model's channel phase error.
fn channel_phasors(m: &RadarModel, layout: &[(f64, f64)], su: f64, se: f64, phase: f64) -> Vec<Cx> {
    layout
        .iter()
        .enumerate()
        .map(|(n, (pa, pe))| {
            let err = m
                .channel_phase_error_deg
                .get(n)
                .copied()
                .unwrap_or(0.0)
                .to_radians();
            Cx::from_polar(1.0, phase + PI * (pa * su + pe * se) + err)
        })
        .collect()
}

fn ray_circle(o: [f64; 2], d: [f64; 2], c: [f64; 2], r: f64) -> Option<f64> {
    let w = [o[0] - c[0], o[1] - c[1]];
    let b = w[0] * d[0] + w[1] * d[1];
    let cc = w[0] * w[0] + w[1] * w[1] - r * r;
    let disc = b * b - cc;
    if disc < 0.0 {
        return None;
    }
    let t = -b - disc.sqrt();
    if t > 0.0 { Some(t) } else { None }
}

/// |64-point DFT|² over the azimuth channels; bin k ↔ spatial phase 2πk/64 per channel.
fn angle_spectrum(ant: &[Cx]) -> Vec<f64> {
    (0..ANGLE_BINS)
        .map(|k| {
            let mut acc = Cx::default();
            for (n, a) in ant.iter().enumerate() {
                let ph = -2.0 * PI * (n * k) as f64 / ANGLE_BINS as f64;
                let (s, c) = ph.sin_cos();
                acc.re += a.re * c - a.im * s;
                acc.im += a.re * s + a.im * c;
            }
            acc.norm2()
        })
        .collect()
}

fn argmax(v: &[f64]) -> usize {
    v.iter()
        .enumerate()
        .max_by(|a, b| a.1.total_cmp(b.1))
        .map(|(i, _)| i)
        .unwrap_or(0)
}

/// The strongest local maximum other than `first` (circular).
fn second_peak(v: &[f64], first: usize) -> Option<usize> {
    let n = v.len();
    (0..n)
        .filter(|&i| i != first)
        .filter(|&i| v[i] >= v[(i + n - 1) % n] && v[i] >= v[(i + 1) % n])
        .filter(|&i| {
            let d = (i as i64 - first as i64).rem_euclid(n as i64);
            d.min(n as i64 - d) >= 4
        })
        .max_by(|a, b| v[*a].total_cmp(&v[*b]))
}

/// Elevation (sin) from the phase of the elevated channels against the matching azimuth channels.
fn elevation_estimate(ant: &[Cx], naz: usize, wx: f64) -> f64 {
    let mut acc = Cx::default();
    for (j, e) in ant.iter().skip(naz).enumerate() {
        let Some(a) = ant.get(j + 2) else { continue };
        // e · conj(a): phase = π·sin(el) (same azimuth position)
        acc.re += e.re * a.re + e.im * a.im;
        acc.im += e.im * a.re - e.re * a.im;
    }
    let _ = wx;
    let s = acc.im.atan2(acc.re) / PI;
    s.clamp(-1.0, 1.0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::world::World;

    fn wall_world(dist: f64, material: &str) -> World {
        let text = format!(
            "[world]\nname = \"wall\"\n[start]\nx_m = 0.0\ny_m = 0.0\n[[walls]]\nfrom = [{dist}, -3.0]\nto = [{dist}, 3.0]\nmaterial = \"{material}\"\n[plan]\nmode = \"sequence\"\n[[plan.steps]]\nkind = \"pause\"\nduration_s = 1.0\n"
        );
        World::from_toml_str(&text, "test").unwrap()
    }

    fn moving(v: f64) -> RadarState {
        RadarState {
            pose: Pose2::default(),
            velocity_mps: [v, 0.0],
            height_m: 0.15,
            t_s: 0.0,
        }
    }

    #[test]
    fn thesis_cfg_derives_spec_numbers() {
        let c = RadarConfig::thesis();
        assert_eq!(c.num_range_bins, 512);
        assert_eq!(c.num_doppler_bins, 32);
        assert_eq!(c.num_tx, 2);
        assert!((c.range_step_m - 0.039).abs() < 0.001, "{}", c.range_step_m);
        assert!((c.max_range_m - 16.0).abs() < 0.1);
        assert!(
            (c.doppler_step_mps - 0.143).abs() < 0.002,
            "{}",
            c.doppler_step_mps
        );
        assert!((c.cfar_range_threshold_db - 9.4).abs() < 0.1);
        assert!(c.clutter_removal);
        assert!((c.frame_period_s - 0.066667).abs() < 1e-6);
    }

    #[test]
    fn wall_at_known_distance_appears_at_that_range() {
        let w = wall_world(3.0, "concrete");
        let sim = RadarSim::new(RadarConfig::thesis(), 1);
        let dets = sim.frame(&w, &moving(0.157), 0);
        let near_boresight: Vec<_> = dets
            .iter()
            .filter(|d| d.azimuth_rad.abs() < 0.15 && d.source == Source::Surface)
            .collect();
        assert!(!near_boresight.is_empty(), "{dets:?}");
        for d in near_boresight {
            assert!((d.y_m - 3.0).abs() < 0.1, "{d:?}");
        }
    }

    /// A 2-TX board facing a wall 3 m away: with the elevation geometry the spots high and low on the wall
    /// come back at their slant range, so the firmware's `y = sqrt(range² − x²)` puts them beyond the wall
    /// (and still at z = 0); the nearest-bin heights put them nearer the wall than the whole band does.
    #[test]
    fn a_two_tx_board_sees_the_walls_heights_beyond_the_wall() {
        let w = wall_world(3.0, "concrete");
        let mean_y = |e: TwoTxElevation| {
            let mut sim = RadarSim::new(RadarConfig::thesis(), 1);
            sim.model.two_tx_elevation = e;
            let mut ys = Vec::new();
            for f in 0..20 {
                for d in sim.frame(&w, &moving(0.157), f) {
                    if d.azimuth_rad.abs() < 0.5 && d.source == Source::Surface {
                        assert_eq!(d.z_m, 0.0, "{d:?}");
                        ys.push(d.y_m);
                    }
                }
            }
            assert!(ys.len() >= 10, "{e:?}: {} points", ys.len());
            ys.iter().sum::<f64>() / ys.len() as f64
        };
        let (flat, band, near) = (
            mean_y(TwoTxElevation::Flat),
            mean_y(TwoTxElevation::Band),
            mean_y(TwoTxElevation::NearestBin),
        );
        eprintln!("mean y of the wall's spots: flat {flat:.3} m, nearest bin {near:.3} m, band {band:.3} m");
        assert!((flat - 3.0).abs() < 0.05, "flat {flat}");
        assert!(band > flat + 0.03, "band {band}, flat {flat}");
        assert!(
            near > flat && near < band,
            "nearest bin {near}, band {band}, flat {flat}"
        );
    }

    /// The share of the nearest bin spans the two: none of it is the flat model, frame for frame; the whole
    /// bin is `NearestBin` as it was before the share was drawn; half of it lies between.
    #[test]
    fn the_nearest_bins_share_runs_from_the_flat_wall_to_the_whole_bin() {
        let w = wall_world(3.0, "concrete");
        let frames = |e: TwoTxElevation, share: f64| {
            let mut sim = RadarSim::new(RadarConfig::thesis(), 1);
            sim.model.two_tx_elevation = e;
            sim.model.two_tx_bin_share = share;
            (0..10)
                .map(|f| sim.frame(&w, &moving(0.157), f))
                .collect::<Vec<_>>()
        };
        assert_eq!(
            frames(TwoTxElevation::NearestBin, 0.0),
            frames(TwoTxElevation::Flat, 1.0)
        );
        let mean_y = |share: f64| {
            let ys: Vec<f64> = frames(TwoTxElevation::NearestBin, share)
                .iter()
                .flatten()
                .filter(|d| d.azimuth_rad.abs() < 0.5 && d.source == Source::Surface)
                .map(|d| d.y_m)
                .collect();
            assert!(ys.len() >= 10, "share {share}: {} points", ys.len());
            ys.iter().sum::<f64>() / ys.len() as f64
        };
        let (none, half, whole) = (mean_y(0.0), mean_y(0.5), mean_y(1.0));
        assert!(none < half && half < whole, "{none} {half} {whole}");
    }

    #[test]
    fn static_doppler_matches_motion() {
        let w = wall_world(3.0, "concrete");
        let sim = RadarSim::new(RadarConfig::thesis(), 2);
        let v = 0.6;
        let dets = sim.frame(&w, &moving(v), 0);
        let step = sim.config.doppler_step_mps;
        let (mut n, mut ok) = (0, 0);
        for d in dets
            .iter()
            .filter(|d| d.source == Source::Surface && d.snr_db > 15.0)
        {
            let expect = -v * d.y_m / d.range_m;
            // quantised to the Doppler step, plus the azimuth error of the 14.5° array
            if (d.doppler_mps - expect).abs() <= 1.5 * step + 0.1 {
                ok += 1;
            }
            n += 1;
        }
        // Clutter removal leaves a faint zero-Doppler residue of strong movers (the subtracted chirp mean):
        // a few points may sit at 0 m/s, the rest must follow the static-world Doppler.
        assert!(n > 3 && ok * 10 >= n * 8, "{ok}/{n}: {dets:?}");
    }

    #[test]
    fn clutter_removal_hides_static_world_when_standing_still() {
        let w = wall_world(3.0, "concrete");
        let mut sim = RadarSim::new(RadarConfig::thesis(), 3);
        sim.model.floor_sigma0_db = None;
        let still = sim.frame(&w, &moving(0.0), 0);
        assert!(still.iter().all(|d| d.source == Source::FalseAlarm), "{still:?}");
        sim.config.clutter_removal = false;
        let off = sim.frame(&w, &moving(0.0), 0);
        assert!(off.iter().filter(|d| d.source == Source::Surface).count() > 3);
    }

    #[test]
    fn frames_are_deterministic_per_seed() {
        let w = World::builtin("thesis_hallway").unwrap();
        let st = RadarState {
            pose: w.start,
            velocity_mps: [0.157, 0.0],
            height_m: 0.15,
            t_s: 3.0,
        };
        let a = RadarSim::new(RadarConfig::thesis(), 7).frame(&w, &st, 5);
        let b = RadarSim::new(RadarConfig::thesis(), 7).frame(&w, &st, 5);
        let c = RadarSim::new(RadarConfig::thesis(), 8).frame(&w, &st, 5);
        assert_eq!(a, b);
        assert_ne!(a, c);
    }

    #[test]
    fn metal_makes_mirror_ghosts() {
        let w = World::builtin("thesis_box").unwrap();
        let mut sim = RadarSim::new(RadarConfig::thesis(), 4);
        sim.config.clutter_removal = false;
        let st = RadarState {
            pose: w.start,
            velocity_mps: [0.0, 0.0],
            height_m: 0.15,
            t_s: 0.0,
        };
        let n_ghost: usize = (0..10)
            .map(|f| {
                sim.frame(&w, &st, f)
                    .iter()
                    .filter(|d| matches!(d.source, Source::Mirror | Source::SecondTrip))
                    .count()
            })
            .sum();
        assert!(n_ghost > 0);
    }

    #[test]
    fn plastic_lets_the_wall_behind_through() {
        let text = "[world]\nname = \"p\"\n[start]\nx_m = 0.0\ny_m = 0.0\n[[walls]]\nfrom = [1.5, -2.0]\nto = [1.5, 2.0]\nmaterial = \"plastic\"\n[[walls]]\nfrom = [3.0, -3.0]\nto = [3.0, 3.0]\nmaterial = \"concrete\"\n[plan]\nmode = \"sequence\"\nsteps = []\n";
        let w = World::from_toml_str(text, "t").unwrap();
        let sim = RadarSim::new(RadarConfig::thesis(), 5);
        let behind: usize = (0..5)
            .map(|f| {
                sim.frame(&w, &moving(0.157), f)
                    .iter()
                    .filter(|d| d.y_m > 2.8 && d.y_m < 3.2)
                    .count()
            })
            .sum();
        assert!(behind > 0);
    }

    proptest::proptest! {
        #![proptest_config(proptest::prelude::ProptestConfig::with_cases(8))]
        #[test]
        fn detections_respect_the_configured_limits(
            x in -2.0f64..6.0, yaw in -3.1f64..3.1, vx in -1.0f64..1.0, vy in -0.3f64..0.3, seed in 0u64..1000
        ) {
            let w = World::builtin("thesis_hallway").unwrap();
            let sim = RadarSim::new(RadarConfig::thesis(), seed);
            let st = RadarState { pose: Pose2 { x_m: x, y_m: 1.0, yaw_rad: yaw }, velocity_mps: [vx, vy], height_m: 0.15, t_s: 1.0 };
            let c = &sim.config;
            for d in sim.frame(&w, &st, 3) {
                proptest::prop_assert!(d.range_m <= c.max_range_m.min(c.range_fov_m.1) + 1e-9);
                proptest::prop_assert!(d.doppler_mps.abs() <= c.max_velocity_mps() + 1e-9);
                let r2 = d.x_m * d.x_m + d.y_m * d.y_m + d.z_m * d.z_m;
                proptest::prop_assert!((r2.sqrt() - d.range_m).abs() < 1e-6);
                let k = d.doppler_mps / c.doppler_step_mps;
                proptest::prop_assert!((k - k.round()).abs() < 1e-6, "Doppler is quantised");
                let kr = d.range_m / c.range_step_m;
                proptest::prop_assert!((kr - kr.round()).abs() < 1e-6, "range is quantised");
            }
        }
    }

    #[test]
    fn angle_fft_resolution_is_the_array_resolution() {
        let sim = RadarSim::new(RadarConfig::thesis(), 0);
        let layout = sim.antenna_layout();
        assert_eq!(layout.len(), 8);
        // a single scatterer at 20° right: the 64-bin peak is within one bin of sin(20°)·32.
        let az: f64 = 20f64.to_radians();
        let ant: Vec<Cx> = layout
            .iter()
            .map(|(p, _)| Cx::from_polar(1.0, PI * p * az.sin()))
            .collect();
        let s = angle_spectrum(&ant);
        let k = argmax(&s) as f64;
        assert!((k - az.sin() * 32.0).abs() <= 1.0, "{k}");
    }
}

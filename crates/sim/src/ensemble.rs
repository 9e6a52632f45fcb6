//! A family of sensor models: the simulated radar and IMU as a seeded distribution instead of one model.
//!
//! Every default of the mapper was tuned on one simulated radar ([`RadarModel::default`]). A rule that fits
//! one sensor model can fail on a real board, so the evaluation maps every world under N members of this
//! family and reports the mean and the worst case (`radarmap eval --ensemble N`).
//!
//! ```
//! let family = sim::ensemble::SensorFamily::new(1);
//! let m = family.member(3);
//! assert_eq!(m, family.member(3)); // reproducible: the member is a pure function of (seed, index)
//! let world = sim::world::World::builtin("l_corridor").unwrap();
//! let varied = m.world(&world); // materials varied, geometry untouched
//! assert_eq!(varied.segments.len(), world.segments.len());
//! let opts = m.offline_options(7, sim::radar::THESIS_CFG);
//! assert_eq!(opts.seed, 7);
//! ```
//!
//! Member 0 is the nominal model (the defaults); members 1.. are drawn uniformly from the ranges below,
//! each from its own ChaCha8 stream seeded by `(family seed, index)`.
//!
//! # What is varied, over what range, and why
//!
//! | parameter | range | why |
//! |---|---|---|
//! | sensitivity `k_db` | 66–73 dB (nominal 70) | TX power tolerance (±1.5 dB per TX), receiver noise figure spread, a radome or cover (1–3 dB two-way); the real captures report wall SNRs of 9–62 dB, which the whole range stays inside |
//! | CFAR offset | −1.5…+3 dB on both `cfarCfg` thresholds | the firmware's log-magnitude (log2 sum) detector and its noise-floor estimate differ from an ideal CA-CFAR by a few dB; boards differ in noise floor shape (the captures' noise 42–111 dB) |
//! | points per frame cap | 128–500 (nominal 500) | the demo's output limit is a build constant; custom builds and UART-limited setups lower it; the real `dynmer1` capture reaches 178 points in a frame |
//! | boresight bias | ±1° | mount alignment and the array's boresight calibration (`compRangeBiasAndRxChanPhase` is left at unity in the shipped `.cfg`) |
//! | channel phase error | σ 0–10° per virtual channel, fixed per board | RX/TX phase mismatch left after (or without) calibration; it shifts each target's angle by an amount that depends on the angle (per-target bias) and raises the angle sidelobes |
//! | angle noise | σ 0–1.5° per target per frame | platform vibration and fluctuating multipath on top of the SNR-driven FFT peak noise the model already has |
//! | range noise | σ 0–2 cm per target per frame | interpolation and chirp nonlinearity; up to half a 3.9 cm range bin, so points move between bins |
//! | σ⁰ per material | ±4 dB | the W-band literature spread for a material class (surface finish, paint, humidity) |
//! | reflectance, specular share | ×0.7–1.3, ×0.8–1.2 (≤ 1) | ε_r spread of a material class and its roughness |
//! | specular lobe | ×0.7–1.5 | roughness |
//! | transmission | −3…+2 dB (≤ 0) | thickness of the panel |
//! | point features | ±4 dBsm | joints, frames, sockets differ from room to room |
//! | diffuse incidence exponent | 1–3 (nominal 2) | Lambertian (1) to smooth (3) rough-surface tails |
//! | grazing reflection | 0–1 (nominal 0) | Fresnel reflection of any dielectric and the Rayleigh roughness criterion both tend to total reflection at grazing incidence: side walls of a corridor mirror the end wall, so images appear beside and behind it |
//! | mirror gain | −3…+6 dB | the strength of multipath images (flat, large walls return more than the ray-tube estimate) |
//! | mirror floor | −30…−20 dB | paths below it are not traced: at −30 dB the concrete end wall of a corridor makes images behind itself |
//! | second trip | −16…−6 dB | the board/radome re-reflection differs with the enclosure |
//! | glint gain | 5–15 (nominal 10) | plate flatness |
//! | floor clutter | σ⁰ −45…−30 dB, out to 1.2–2.5 m | smooth tile or linoleum (−45) to rough concrete or carpet (−30), with the radar 0.15 m high |
//! | false alarms | ×0.5–3 | noise statistics differ from the exponential law (interference, spurs) |
//! | 2-TX heights (`two_tx_bin_share`) | the nearest range bin's heights, 0–1 of the bin | a 2-TX board's firmware reports `y = sqrt(range² − x²)` whatever a return's height, so a spot above or below the radar reads beyond where it is; an extended wall's echo in one direction comes mostly from the heights that share the nearest range bin with the radar's (the stationary point of the slant range): a smooth wall's from the radar's height alone (0), a rough wall's from the whole bin (1). Member 0 keeps the nominal flat model (every number before issue 19's session 20) |
//! | IMU heading drift | ±2°/min | BNO055 IMU-mode fusion: bias left after its own calibration (0.5°/min nominal) |
//! | IMU bias instability | 0–2e-5 rad/s per √s | the drift rate wanders with temperature |
//! | IMU heading random walk | 2e-4–2e-3 rad/√s | angle random walk of the fused heading |
//! | IMU gyro scale error | ±1 % | BNO055 gyro sensitivity tolerance (datasheet ±1 % typical): 1.8° per 180° turn |
//! | IMU heading / rate noise | σ 0.1–0.4° / 0.1–0.4 °/s | the chip's output jitter (nominal 0.2° and 0.2 °/s) |

use std::collections::BTreeMap;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::offline::OfflineOptions;
use crate::radar::{RadarModel, TwoTxElevation, mix64};
use crate::robot::ImuErrors;
use crate::world::World;

/// How one material of the world is varied.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct MaterialVariation {
    /// Added to σ⁰, dB.
    pub sigma0_offset_db: f64,
    /// Factor on |Γ|².
    pub reflectance_scale: f64,
    /// Factor on the specular share.
    pub specular_scale: f64,
    /// Factor on the specular lobe width.
    pub lobe_scale: f64,
    /// Added to the one-way transmission, dB (the result stays ≤ 0).
    pub transmission_offset_db: f64,
    /// Added to the point features' RCS, dB.
    pub feature_offset_db: f64,
}

impl Default for MaterialVariation {
    fn default() -> Self {
        MaterialVariation {
            sigma0_offset_db: 0.0,
            reflectance_scale: 1.0,
            specular_scale: 1.0,
            lobe_scale: 1.0,
            transmission_offset_db: 0.0,
            feature_offset_db: 0.0,
        }
    }
}

/// One member of the family: a radar model, material variations and IMU errors.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SensorModel {
    /// Index in the family (0 = nominal).
    pub index: u64,
    /// Radar physics.
    pub radar: RadarModel,
    /// Per material name (the built-in names; a world's own materials are left as written).
    pub materials: BTreeMap<String, MaterialVariation>,
    /// IMU errors.
    pub imu: ImuErrors,
}

impl SensorModel {
    /// The nominal model (what the project was tuned on).
    pub fn nominal() -> SensorModel {
        SensorModel {
            index: 0,
            radar: RadarModel::default(),
            materials: BTreeMap::new(),
            imu: ImuErrors::default(),
        }
    }

    /// `world` with this member's materials (geometry, people and plan untouched).
    pub fn world(&self, world: &World) -> World {
        let mut w = world.clone();
        for (name, mat) in w.materials.iter_mut() {
            let Some(v) = self.materials.get(name) else {
                continue;
            };
            mat.sigma0_db += v.sigma0_offset_db;
            mat.reflectance = (mat.reflectance * v.reflectance_scale).clamp(0.0, 1.0);
            mat.specular_fraction = (mat.specular_fraction * v.specular_scale).clamp(0.0, 1.0);
            mat.specular_lobe_deg *= v.lobe_scale;
            if !mat.is_opaque() {
                mat.transmission_db = (mat.transmission_db + v.transmission_offset_db).min(0.0);
            }
            mat.feature_rcs_dbsm += v.feature_offset_db;
        }
        w
    }

    /// Removes one named error source from this member (developer tools' ablations): the names of
    /// [`OfflineOptions::remove_error_source`], and `materials` (the world's materials as written: no
    /// variation); an unknown name is refused.
    pub fn remove_error_source(&mut self, what: &str) -> Result<(), crate::offline::UnknownErrorSource> {
        if what == "materials" {
            self.materials.clear();
            return Ok(());
        }
        crate::offline::remove_error_source(&mut self.radar, &mut self.imu, what)
    }

    /// Offline generation options for this member with noise seed `seed` and the radar `.cfg` text.
    pub fn offline_options(&self, seed: u64, cfg_text: &str) -> OfflineOptions {
        OfflineOptions {
            seed,
            cfg_text: cfg_text.to_string(),
            model: self.radar.clone(),
            imu_errors: self.imu,
            ..OfflineOptions::default()
        }
    }
}

/// The family: a seed; [`SensorFamily::member`] draws member `k`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SensorFamily {
    /// Family seed.
    pub seed: u64,
}

/// The materials the family varies (the built-in table).
pub const VARIED_MATERIALS: [&str; 7] = [
    "concrete",
    "drywall",
    "plastic",
    "cardboard",
    "wood",
    "glass",
    "metal",
];

impl SensorFamily {
    /// The family with `seed`.
    pub fn new(seed: u64) -> SensorFamily {
        SensorFamily { seed }
    }

    /// Member `index` (0 = nominal).
    pub fn member(&self, index: u64) -> SensorModel {
        if index == 0 {
            return SensorModel::nominal();
        }
        let mut rng = ChaCha8Rng::seed_from_u64(mix64(self.seed ^ mix64(index ^ 0xE45E_3B1E)));
        let mut u = |lo: f64, hi: f64| rng.random_range(lo..=hi);
        let nominal = RadarModel::default();
        let k_db = u(66.0, 73.0);
        let cfar_offset_db = u(-1.5, 3.0);
        let max_points = u(128.0, 500.0).round() as usize;
        let azimuth_bias_deg = u(-1.0, 1.0);
        let phase_sigma = u(0.0, 10.0);
        // 2 TX x 4 RX azimuth + 4 elevated channels at most (12 virtual channels of the AWR1843)
        let channel_phase_error_deg: Vec<f64> = (0..12)
            .map(|_| {
                // uniform with the same σ: ±σ·√3
                u(-1.0, 1.0) * phase_sigma * 3f64.sqrt()
            })
            .collect();
        let angle_noise_deg = u(0.0, 1.5);
        let range_noise_m = u(0.0, 0.02);
        let diffuse_cos_exponent = u(1.0, 3.0);
        let grazing_reflection = u(0.0, 1.0);
        let mirror_gain_db = u(-3.0, 6.0);
        let min_mirror_db = u(-30.0, -20.0);
        let second_trip_db = u(-16.0, -6.0);
        let glint_gain = u(5.0, 15.0);
        let floor_sigma0_db = u(-45.0, -30.0);
        let floor_far_m = u(1.2, 2.5);
        let false_alarm_scale = 10f64.powf(u(0.5f64.log10(), 3f64.log10()));
        let mut materials = BTreeMap::new();
        for name in VARIED_MATERIALS {
            materials.insert(
                name.to_string(),
                MaterialVariation {
                    sigma0_offset_db: u(-4.0, 4.0),
                    reflectance_scale: u(0.7, 1.3),
                    specular_scale: u(0.8, 1.2),
                    lobe_scale: u(0.7, 1.5),
                    transmission_offset_db: u(-3.0, 2.0),
                    feature_offset_db: u(-4.0, 4.0),
                },
            );
        }
        let sign = if u(0.0, 1.0) < 0.5 { -1.0 } else { 1.0 };
        let imu = ImuErrors {
            drift_rps: sign * u(0.0, 2.0f64 / 60.0).to_radians(),
            drift_walk_rps_per_sqrt_s: u(0.0, 2e-5),
            random_walk_rad_per_sqrt_s: u(2e-4, 2e-3),
            gyro_scale_error: u(-0.01, 0.01),
            heading_noise_rad: u(0.1, 0.4).to_radians(),
            gyro_noise_rps: u(0.1, 0.4).to_radians(),
            ..ImuErrors::default()
        };
        // Drawn last, so that every other parameter is the one the members had before it was drawn.
        let two_tx_bin_share = u(0.0, 1.0);
        SensorModel {
            index,
            radar: RadarModel {
                two_tx_elevation: TwoTxElevation::NearestBin,
                two_tx_bin_share,
                k_db,
                cfar_offset_db,
                max_points,
                azimuth_bias_deg,
                channel_phase_error_deg,
                angle_noise_deg,
                range_noise_m,
                diffuse_cos_exponent,
                grazing_reflection,
                mirror_gain_db,
                min_mirror_db,
                second_trip_db: Some(second_trip_db),
                glint_gain,
                floor_sigma0_db: Some(floor_sigma0_db),
                floor_range_m: (nominal.floor_range_m.0, floor_far_m),
                false_alarm_scale,
                ..nominal
            },
            materials,
            imu,
        }
    }

    /// Members `1..=n`.
    pub fn members(&self, n: u64) -> Vec<SensorModel> {
        (1..=n).map(|k| self.member(k)).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::radar::{RadarConfig, RadarSim, RadarState, Source};
    use crate::world::Pose2;

    #[test]
    fn members_are_reproducible_and_differ() {
        let f = SensorFamily::new(1);
        assert_eq!(f.member(2), f.member(2));
        assert_ne!(f.member(2), f.member(3));
        assert_ne!(SensorFamily::new(2).member(2), f.member(2));
        assert_eq!(f.member(0), SensorModel::nominal());
    }

    #[test]
    fn members_stay_inside_the_documented_ranges() {
        let f = SensorFamily::new(9);
        for m in f.members(40) {
            let r = &m.radar;
            assert!((66.0..=73.0).contains(&r.k_db));
            assert!((-1.5..=3.0).contains(&r.cfar_offset_db));
            assert!((128..=500).contains(&r.max_points));
            assert!(r.azimuth_bias_deg.abs() <= 1.0);
            assert!(
                r.channel_phase_error_deg
                    .iter()
                    .all(|e| e.abs() <= 10.0 * 3f64.sqrt() + 1e-9)
            );
            assert!((0.0..=1.0).contains(&r.grazing_reflection));
            assert_eq!(r.two_tx_elevation, TwoTxElevation::NearestBin);
            assert!((0.0..=1.0).contains(&r.two_tx_bin_share));
            assert!(m.imu.gyro_scale_error.abs() <= 0.01);
            assert!(m.imu.drift_rps.abs() <= (2.0f64 / 60.0).to_radians() + 1e-12);
            assert_eq!(m.materials.len(), VARIED_MATERIALS.len());
        }
    }

    #[test]
    fn varied_world_keeps_geometry_and_changes_materials() {
        let w = World::builtin("lab").unwrap();
        let m = SensorFamily::new(1).member(1);
        let v = m.world(&w);
        assert_eq!(v.segments, w.segments);
        assert_eq!(v.plan, w.plan);
        assert_ne!(v.materials, w.materials);
        for (name, mat) in &v.materials {
            assert!(mat.reflectance <= 1.0 && mat.transmission_db <= 0.0, "{name}");
        }
    }

    /// Grazing reflection makes a concrete corridor mirror its end wall: images appear where the nominal
    /// model (constant specular weight, concrete below the mirror floor) has none.
    #[test]
    fn grazing_reflection_makes_corridor_images() {
        let w = World::builtin("thesis_hallway").unwrap();
        let st = RadarState {
            pose: Pose2 {
                x_m: w.start.x_m + 1.0,
                ..w.start
            },
            velocity_mps: [0.157 * w.start.yaw_rad.cos(), 0.157 * w.start.yaw_rad.sin()],
            height_m: 0.15,
            t_s: 2.0,
        };
        let count = |model: RadarModel| -> usize {
            let sim = RadarSim {
                model,
                ..RadarSim::new(RadarConfig::thesis(), 3)
            };
            (0..6)
                .map(|f| {
                    sim.frame(&w, &st, f)
                        .iter()
                        .filter(|d| d.source == Source::Mirror)
                        .count()
                })
                .sum()
        };
        let nominal = count(RadarModel::default());
        let grazing = count(RadarModel {
            grazing_reflection: 1.0,
            min_mirror_db: -30.0,
            mirror_gain_db: 6.0,
            ..RadarModel::default()
        });
        assert!(grazing > nominal, "{grazing} vs {nominal}");
    }

    /// A boresight bias turns every point of a wall ahead by that angle.
    #[test]
    fn azimuth_bias_turns_the_points() {
        let text = "[world]\nname = \"wall\"\n[start]\nx_m = 0.0\ny_m = 0.0\n[[walls]]\nfrom = [3.0, -3.0]\nto = [3.0, 3.0]\nmaterial = \"concrete\"\n[plan]\nmode = \"sequence\"\nsteps = []\n";
        let w = World::from_toml_str(text, "t").unwrap();
        let st = RadarState {
            pose: Pose2::default(),
            velocity_mps: [0.157, 0.0],
            height_m: 0.15,
            t_s: 0.0,
        };
        let mean_x = |bias: f64| -> f64 {
            let sim = RadarSim {
                model: RadarModel {
                    azimuth_bias_deg: bias,
                    floor_sigma0_db: None,
                    false_alarm_scale: 0.0,
                    ..RadarModel::default()
                },
                ..RadarSim::new(RadarConfig::thesis(), 5)
            };
            let xs: Vec<f64> = (0..8)
                .flat_map(|f| sim.frame(&w, &st, f))
                .filter(|d| d.source == Source::Surface && d.azimuth_rad.abs() < 0.3)
                .map(|d| d.azimuth_rad)
                .collect();
            xs.iter().sum::<f64>() / xs.len().max(1) as f64
        };
        let d = mean_x(8.0) - mean_x(0.0);
        // 8° of bias moves the points near boresight to the right (measured 2.7°: the wall's points also
        // come and go at the window's edges), and the other way for a bias to the left
        assert!(d > 1.5f64.to_radians(), "{}", d.to_degrees());
        assert!(mean_x(-8.0) < mean_x(0.0));
    }
}

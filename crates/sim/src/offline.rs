//! Offline generation: run a world's motion plan as fast as the CPU allows and return what the daemon
//! would have received, time-ordered: the radar data port's bytes per frame (byte-exact via the awr1843
//! encoder, with the TLVs the `.cfg`'s `guiMonitor` asks for) and the IMU samples exactly as the real
//! bno055 driver reports them (the driver runs against the register-level emulator over an in-memory
//! transport with a manual clock), plus the truth.
//!
//! ```no_run
//! let world = sim::world::World::builtin("thesis_hallway").unwrap();
//! let run = sim::offline::generate(&world, &sim::offline::OfflineOptions::default()).unwrap();
//! for ev in &run.events {
//!     match ev {
//!         sim::offline::Event::Radar { stamp_ns, bytes, .. } => { let _ = (stamp_ns, bytes.len()); }
//!         sim::offline::Event::Imu { sample } => { let _ = sample.yaw_rad; }
//!     }
//! }
//! ```

use awr1843::{Frame, Point, SideInfo, Stats, Temperature, TlvRepr};
use bno055::emulator::{Emulator, EmulatorConfig, Loopback, Truth};
use bno055::{Bno055, Clock, ManualClock, Sample};

use crate::radar::{RadarConfig, RadarModel, RadarSim, SimDetection, THESIS_CFG, TwoTxElevation};
use crate::robot::{BodyState, ImuErrors, ImuTruth, ScriptOptions, interpolate, scripted_trajectory};
use crate::truth::{TimedPose, trajectory_in_map};
use crate::world::World;

/// What to generate.
#[derive(Debug, Clone)]
pub struct OfflineOptions {
    /// seed of everything random
    pub seed: u64,
    /// the `.cfg` the daemon would send (its limits shape the radar output)
    pub cfg_text: String,
    /// radar physics
    pub model: RadarModel,
    /// IMU sample rate, Hz (the daemon's polling rate)
    pub imu_rate_hz: f64,
    /// IMU error model
    pub imu_errors: ImuErrors,
    /// run the real bno055 driver against the emulator (true) or skip the IMU (false)
    pub imu: bool,
    /// seconds of standing still before the plan starts (sensor warm-up)
    pub lead_in_s: f64,
}

/// A name [`OfflineOptions::remove_error_source`] does not know.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error(
    "unknown error source {0:?} (mirror, second_trip, floor, false_alarm, angle, range, bias, imu, imu_drift, imu_scale)"
)]
pub struct UnknownErrorSource(pub String);

/// A 2-TX elevation geometry [`OfflineOptions::set_two_tx_elevation`] does not know.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown 2-TX elevation geometry {0:?} (flat, band, nearest_bin)")]
pub struct UnknownTwoTxElevation(pub String);

impl OfflineOptions {
    /// Gives the 2-TX radar one named elevation geometry instead of its own (developer tools):
    /// `flat` (every return at the radar's height), `band` (the whole band the beam sees) or
    /// `nearest_bin` (the whole nearest range bin, `two_tx_bin_share` 1); an unknown name is refused.
    pub fn set_two_tx_elevation(&mut self, name: &str) -> Result<(), UnknownTwoTxElevation> {
        self.model.two_tx_elevation = match name {
            "flat" => TwoTxElevation::Flat,
            "band" => TwoTxElevation::Band,
            "nearest_bin" => {
                self.model.two_tx_bin_share = 1.0;
                TwoTxElevation::NearestBin
            }
            other => return Err(UnknownTwoTxElevation(other.to_string())),
        };
        Ok(())
    }

    /// Removes one named error source from the radar model or the IMU (developer tools' ablations:
    /// `mirror`, `second_trip`, `floor`, `false_alarm`, `angle`, `range`, `bias`, `imu`, `imu_drift`,
    /// `imu_scale`, `detector` (sensitivity, CFAR offset and point cap back to nominal), `surface` (the
    /// diffuse exponent, the grazing reflection and the glint gain back to nominal)); an unknown name is
    /// refused. A sensor-model member also takes `materials`
    /// ([`crate::ensemble::SensorModel::remove_error_source`]).
    pub fn remove_error_source(&mut self, what: &str) -> Result<(), UnknownErrorSource> {
        remove_error_source(&mut self.model, &mut self.imu_errors, what)
    }
}

/// [`OfflineOptions::remove_error_source`] on a radar model and IMU errors.
pub(crate) fn remove_error_source(
    model: &mut RadarModel,
    imu_errors: &mut ImuErrors,
    what: &str,
) -> Result<(), UnknownErrorSource> {
    let nominal = RadarModel::default();
    match what {
        "mirror" => model.min_mirror_db = 1e9,
        "second_trip" => model.second_trip_db = None,
        "floor" => model.floor_sigma0_db = None,
        "false_alarm" => model.false_alarm_scale = 0.0,
        "angle" => model.angle_noise_deg = 0.0,
        "range" => model.range_noise_m = 0.0,
        "bias" => {
            model.azimuth_bias_deg = 0.0;
            model.channel_phase_error_deg.clear();
        }
        "imu" => *imu_errors = ImuErrors::default(),
        "imu_drift" => {
            imu_errors.drift_rps = 0.0;
            imu_errors.drift_walk_rps_per_sqrt_s = 0.0;
        }
        "imu_scale" => imu_errors.gyro_scale_error = 0.0,
        "detector" => {
            model.k_db = nominal.k_db;
            model.cfar_offset_db = nominal.cfar_offset_db;
            model.max_points = nominal.max_points;
        }
        "surface" => {
            model.diffuse_cos_exponent = nominal.diffuse_cos_exponent;
            model.grazing_reflection = nominal.grazing_reflection;
            model.glint_gain = nominal.glint_gain;
        }
        other => return Err(UnknownErrorSource(other.to_string())),
    }
    Ok(())
}

impl Default for OfflineOptions {
    fn default() -> Self {
        OfflineOptions {
            seed: 1,
            cfg_text: THESIS_CFG.to_string(),
            model: RadarModel::default(),
            imu_rate_hz: 50.0,
            imu_errors: ImuErrors::default(),
            imu: true,
            lead_in_s: 0.0,
        }
    }
}

/// One input the daemon would see.
#[derive(Debug, Clone, PartialEq)]
pub enum Event {
    /// A complete data-port packet.
    Radar {
        /// host time when the last byte arrived, ns since the start of the run
        stamp_ns: u64,
        /// the frame counter in the packet
        frame_number: u32,
        /// the packet (header, TLVs, padding)
        bytes: Vec<u8>,
    },
    /// An IMU sample as `bno055::Bno055::read_sample` returned it (stamp in `sample.stamp_ns`).
    Imu {
        /// the sample
        sample: Sample,
    },
}

impl Event {
    /// Host time of the event, ns.
    pub fn stamp_ns(&self) -> u64 {
        match self {
            Event::Radar { stamp_ns, .. } => *stamp_ns,
            Event::Imu { sample } => sample.stamp_ns,
        }
    }
}

/// A generated run.
#[derive(Debug, Clone)]
pub struct OfflineRun {
    /// time-ordered inputs
    pub events: Vec<Event>,
    /// the true body trajectory, world frame, 10 ms steps
    pub truth_body: Vec<BodyState>,
    /// the true trajectory in the map frame
    pub truth: Vec<TimedPose>,
    /// the detections of every frame with their true sources (same order as the radar events)
    pub detections: Vec<Vec<SimDetection>>,
    /// the radar limits used
    pub radar: RadarConfig,
}

/// Generation failures.
#[derive(Debug, thiserror::Error)]
pub enum OfflineError {
    /// The `.cfg` lacks what the model needs.
    #[error("radar cfg: {0}")]
    Cfg(#[from] crate::radar::CfgError),
    /// The bno055 driver could not bring the emulated chip up.
    #[error("imu bring-up: {0}")]
    Imu(String),
}

/// Which TLVs the demo sends, from `guiMonitor` (defaults: points + side info only).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct GuiMonitor {
    /// TLV 1 + 7 (1) or TLV 1 only (2), 0 = none
    pub detected_objects: u32,
    /// TLV 2
    pub range_profile: bool,
    /// TLV 6 + 9
    pub stats: bool,
}

impl GuiMonitor {
    /// From `.cfg` text.
    pub fn from_cfg_str(text: &str) -> GuiMonitor {
        let mut g = GuiMonitor {
            detected_objects: 1,
            range_profile: false,
            stats: false,
        };
        for line in text.lines() {
            let toks: Vec<&str> = line.split_whitespace().collect();
            if toks.first() == Some(&"guiMonitor") && toks.len() >= 8 {
                let v = |i: usize| toks.get(i).and_then(|t| t.parse::<u32>().ok()).unwrap_or(0);
                g = GuiMonitor {
                    detected_objects: v(2),
                    range_profile: v(3) != 0,
                    stats: v(7) != 0,
                };
            }
        }
        g
    }
}

/// Encode one frame as the demo would (SDK 3.x, xWR18xx).
pub fn encode_frame(
    frame_number: u32,
    dets: &[SimDetection],
    cfg: &RadarConfig,
    gui: &GuiMonitor,
    version: u32,
) -> Vec<u8> {
    let points: Vec<Point> = dets
        .iter()
        .map(|d| Point {
            x_m: d.x_m as f32,
            y_m: d.y_m as f32,
            z_m: d.z_m as f32,
            doppler_mps: d.doppler_mps as f32,
        })
        .collect();
    let side: Vec<SideInfo> = dets
        .iter()
        .map(|d| SideInfo {
            snr_centi_db: (d.snr_db * 10.0).round().clamp(i16::MIN as f64, i16::MAX as f64) as i16,
            noise_centi_db: (d.noise_db * 10.0)
                .round()
                .clamp(i16::MIN as f64, i16::MAX as f64) as i16,
        })
        .collect();
    let mut tlvs = Vec::new();
    if gui.detected_objects == 1 || gui.detected_objects == 2 {
        // SDK 3.x sends TLV 1 even with 0 points (spec §1.4); TLV 7 only with points and mode 1.
        tlvs.push(TlvRepr::DetectedPoints(points.clone()));
        if gui.detected_objects == 1 && !points.is_empty() {
            tlvs.push(TlvRepr::SideInfo(side));
        }
    }
    if gui.range_profile {
        // Q9 log2 magnitude: dB = v / 512 · 20·log10(2); noise floor plus the detections' peaks.
        let q = |db: f64| (db / (20.0 * 2f64.log10()) * 512.0).clamp(0.0, 65535.0) as u16;
        let mut prof = vec![q(55.0); cfg.num_range_bins];
        for d in dets {
            let bin = (d.range_m / cfg.range_step_m).round() as usize;
            if let Some(v) = prof.get_mut(bin) {
                *v = (*v).max(q(55.0 + d.snr_db));
            }
        }
        tlvs.push(TlvRepr::RangeProfile(prof));
    }
    if gui.stats {
        tlvs.push(TlvRepr::Stats(Stats {
            inter_frame_processing_time_us: 4200 + 8 * points.len() as u32,
            transmit_output_time_us: 1100,
            inter_frame_processing_margin_us: 52_000,
            inter_chirp_processing_margin_us: 0,
            active_frame_cpu_load_pct: 12,
            inter_frame_cpu_load_pct: 7,
        }));
        tlvs.push(TlvRepr::Temperature(Temperature {
            report_valid: 0,
            time_ms: (frame_number as f64 * cfg.frame_period_s * 1000.0) as u32,
            rx_c: [41, 41, 42, 41],
            tx_c: [45, 45, 44],
            pm_c: 43,
            dig_c: [40, 40],
        }));
    }
    let cycles = ((frame_number as f64 * cfg.frame_period_s * 200e6) as u64 & 0xFFFF_FFFF) as u32;
    let mut f = Frame::from_detections(frame_number, &points, &[]).with_time_cpu_cycles(cycles);
    f.tlvs = tlvs;
    f.version = version;
    f.to_bytes()
}

/// Time the data port needs for `n` bytes at `baud` (8N1), ns.
pub fn uart_time_ns(n: usize, baud: u32) -> u64 {
    (n as u64 * 10 * 1_000_000_000) / u64::from(baud.max(1))
}

/// The radar frames of a body trajectory: for each frame, its start time (s) and detections.
pub fn radar_frames(world: &World, body: &[BodyState], sim: &RadarSim) -> Vec<(f64, Vec<SimDetection>)> {
    let t_end = body.last().map(|b| b.t_s).unwrap_or(0.0);
    let period = sim.config.frame_period_s.max(1e-3);
    let n = (t_end / period).floor() as u32 + 1;
    (0..n)
        .map(|k| {
            let t = k as f64 * period;
            let st = interpolate(body, t).radar_state(&world.robot);
            (t, sim.frame(world, &st, k))
        })
        .collect()
}

/// Run `world`'s plan (scripted kinematics) and produce the daemon's inputs.
pub fn generate(world: &World, opts: &OfflineOptions) -> Result<OfflineRun, OfflineError> {
    let cfg = RadarConfig::from_cfg_str(&opts.cfg_text)?;
    let gui = GuiMonitor::from_cfg_str(&opts.cfg_text);
    let mut sim = RadarSim::new(cfg.clone(), opts.seed);
    sim.model = opts.model.clone();
    let mut plan = world.plan.clone();
    if opts.lead_in_s > 0.0 {
        plan.insert(
            0,
            crate::world::PlanStep::Pause {
                duration_s: opts.lead_in_s,
            },
        );
    }
    let body = scripted_trajectory(&plan, &world.robot, world.start, &ScriptOptions::default());
    let frames = radar_frames(world, &body, &sim);
    let mut events = Vec::with_capacity(frames.len() * 5);
    let mut detections = Vec::with_capacity(frames.len());
    for (k, (t, dets)) in frames.into_iter().enumerate() {
        let bytes = encode_frame(k as u32, &dets, &cfg, &gui, awr1843::frame::DEFAULT_VERSION);
        // processing ≈ 5 ms after the frame's chirps, then the UART transfer at 921600 baud
        let stamp_ns = (t * 1e9) as u64 + 5_000_000 + uart_time_ns(bytes.len(), 921_600);
        events.push(Event::Radar {
            stamp_ns,
            frame_number: k as u32,
            bytes,
        });
        detections.push(dets);
    }
    if opts.imu {
        events.extend(
            imu_samples(&body, opts)?
                .into_iter()
                .map(|sample| Event::Imu { sample }),
        );
    }
    events.sort_by_key(|e| e.stamp_ns());
    Ok(OfflineRun {
        events,
        truth: trajectory_in_map(world, &body),
        truth_body: body,
        detections,
        radar: cfg,
    })
}

/// IMU samples along a body trajectory: the bno055 driver polling the emulator (fed with the truth
/// plus drift) through an in-memory transport.
pub fn imu_samples(body: &[BodyState], opts: &OfflineOptions) -> Result<Vec<Sample>, OfflineError> {
    let clock = ManualClock::new(0);
    let emu = Emulator::new(EmulatorConfig {
        seed: opts.seed ^ 0xB0055,
        yaw_offset_rad: opts.imu_errors.yaw_offset_rad,
        noise: bno055::emulator::Noise {
            angle_rad: opts.imu_errors.heading_noise_rad,
            gyro_rps: opts.imu_errors.gyro_noise_rps,
            ..bno055::emulator::Noise::default()
        },
        ..EmulatorConfig::default()
    });
    let mut drv = Bno055::new(Loopback::new(emu, clock.clone()), clock.clone());
    let cfg = bno055::Config {
        mode: bno055::FusionMode::Imu,
        ..bno055::Config::default()
    };
    drv.bring_up(&cfg).map_err(|e| OfflineError::Imu(e.to_string()))?;
    let boot_ns = clock.now_ns();
    let mut truth = ImuTruth::new(opts.imu_errors, opts.seed);
    let t_end = body.last().map(|b| b.t_s).unwrap_or(0.0);
    let dt = 1.0 / opts.imu_rate_hz.max(1.0);
    let mut out = Vec::new();
    let mut k = 0u64;
    loop {
        let t = k as f64 * dt;
        if t > t_end {
            break;
        }
        k += 1;
        let t_ns = boot_ns + (t * 1e9) as u64;
        if clock.now_ns() < t_ns {
            clock.advance_to(t_ns);
        }
        let b = interpolate(body, t);
        let (yaw, rate) = truth.at(&b);
        let accel = [0.0, 0.0, 0.0];
        drv.transport_mut().emulator.set_truth(Truth {
            yaw_rad: yaw,
            yaw_rate_rps: rate,
            lin_accel_mps2: accel,
            ..Truth::default()
        });
        if let Ok(mut s) = drv.read_sample() {
            s.stamp_ns = s.stamp_ns.saturating_sub(boot_ns);
            out.push(s);
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use awr1843::{DecoderConfig, FrameDecoder};

    /// The developer tools' geometry names: each sets its geometry (the whole bin for `nearest_bin`), and
    /// an unknown one is refused and changes nothing.
    #[test]
    fn two_tx_elevation_names_set_the_geometry_or_are_refused() {
        let mut o = OfflineOptions::default();
        o.model.two_tx_bin_share = 0.3;
        o.set_two_tx_elevation("band").unwrap();
        assert_eq!(o.model.two_tx_elevation, TwoTxElevation::Band);
        assert_eq!(o.model.two_tx_bin_share, 0.3);
        o.set_two_tx_elevation("nearest_bin").unwrap();
        assert_eq!(o.model.two_tx_elevation, TwoTxElevation::NearestBin);
        assert_eq!(o.model.two_tx_bin_share, 1.0);
        let before = o.model.clone();
        assert!(o.set_two_tx_elevation("tilted").is_err());
        assert_eq!(o.model, before);
        o.set_two_tx_elevation("flat").unwrap();
        assert_eq!(o.model.two_tx_elevation, TwoTxElevation::Flat);
    }

    /// The ablations `detector` and `surface` put a member's drawn parameters back to nominal and touch
    /// nothing else; every name the tools document is known, and an unknown one is refused unchanged.
    #[test]
    fn error_sources_are_removed_by_name() {
        let member = crate::ensemble::SensorFamily::new(1).member(3);
        let mut o = member.offline_options(1, "");
        let nominal = crate::radar::RadarModel::default();
        assert_ne!(o.model.k_db, nominal.k_db);
        o.remove_error_source("detector").unwrap();
        assert_eq!(
            (o.model.k_db, o.model.cfar_offset_db, o.model.max_points),
            (nominal.k_db, nominal.cfar_offset_db, nominal.max_points)
        );
        assert_eq!(o.model.glint_gain, member.radar.glint_gain);
        o.remove_error_source("surface").unwrap();
        assert_eq!(
            (
                o.model.diffuse_cos_exponent,
                o.model.grazing_reflection,
                o.model.glint_gain
            ),
            (
                nominal.diffuse_cos_exponent,
                nominal.grazing_reflection,
                nominal.glint_gain
            )
        );
        assert_eq!(o.model.angle_noise_deg, member.radar.angle_noise_deg);
        for name in [
            "mirror",
            "second_trip",
            "floor",
            "false_alarm",
            "angle",
            "range",
            "bias",
            "imu",
            "imu_drift",
            "imu_scale",
        ] {
            o.remove_error_source(name).unwrap();
        }
        let before = o.model.clone();
        assert!(o.remove_error_source("weather").is_err());
        assert_eq!(o.model, before);
        // A member also drops its materials' variation: its world is the world as written.
        let world = World::builtin("thesis_hallway").unwrap();
        let mut m = member.clone();
        assert_ne!(m.world(&world).materials, world.materials);
        m.remove_error_source("materials").unwrap();
        assert_eq!(m.world(&world).materials, world.materials);
        m.remove_error_source("detector").unwrap();
        assert_eq!(m.radar.k_db, nominal.k_db);
        assert!(m.remove_error_source("weather").is_err());
    }

    fn short_world() -> World {
        let text = "[world]\nname = \"w\"\n[start]\nx_m = 0.0\ny_m = 0.0\n[[walls]]\nfrom = [3.0, -2.0]\nto = [3.0, 2.0]\nmaterial = \"concrete\"\n[plan]\nmode = \"sequence\"\n[[plan.steps]]\nkind = \"straight\"\nduration_s = 1.5\nspeed = 1.0\n";
        World::from_toml_str(text, "t").unwrap()
    }

    #[test]
    fn frames_decode_with_the_awr1843_decoder_and_show_the_wall() {
        let w = short_world();
        let run = generate(
            &w,
            &OfflineOptions {
                imu: false,
                ..OfflineOptions::default()
            },
        )
        .unwrap();
        let mut dec = FrameDecoder::new(DecoderConfig::default());
        let mut ranges = Vec::new();
        let mut n_frames = 0;
        for e in &run.events {
            if let Event::Radar { bytes, .. } = e {
                dec.decode_all(bytes, |f| {
                    let f = f.expect("clean stream");
                    n_frames += 1;
                    ranges.extend(
                        f.detections()
                            .filter(|d| d.azimuth_rad.abs() < 0.1)
                            .map(|d| d.y_m),
                    );
                });
            }
        }
        assert_eq!(n_frames, run.detections.len());
        assert!(n_frames >= 20);
        // The radar sits 0.10 m ahead of the axle: the wall is 2.9 m away at the start, less later.
        let near_wall = ranges.iter().filter(|y| (2.6..3.0).contains(*y)).count();
        assert!(near_wall >= n_frames / 2, "{near_wall} of {ranges:?}");
    }

    #[test]
    fn generation_is_deterministic_per_seed() {
        let w = short_world();
        let o = OfflineOptions::default();
        let a = generate(&w, &o).unwrap();
        let b = generate(&w, &o).unwrap();
        assert_eq!(a.events, b.events);
        let c = generate(&w, &OfflineOptions { seed: 2, ..o }).unwrap();
        assert_ne!(a.events, c.events);
    }

    #[test]
    fn imu_samples_follow_the_truth_with_an_offset() {
        let w = World::builtin("thesis_box").unwrap();
        let run = generate(
            &w,
            &OfflineOptions {
                model: RadarModel {
                    floor_sigma0_db: None,
                    ..RadarModel::default()
                },
                ..OfflineOptions::default()
            },
        )
        .unwrap();
        let imu: Vec<&Sample> = run
            .events
            .iter()
            .filter_map(|e| {
                if let Event::Imu { sample } = e {
                    Some(sample)
                } else {
                    None
                }
            })
            .collect();
        assert!(imu.len() > 100);
        assert!(imu.windows(2).all(|p| p[1].stamp_ns > p[0].stamp_ns));
        // the box world turns 360° CCW: the yaw rate is positive in the middle of the run
        let mid = imu[imu.len() / 2];
        assert!(mid.yaw_rate_rps > 0.2, "{mid:?}");
    }

    #[test]
    fn gui_monitor_selects_tlvs() {
        let g = GuiMonitor::from_cfg_str(THESIS_CFG);
        assert_eq!(
            g,
            GuiMonitor {
                detected_objects: 1,
                range_profile: true,
                stats: true
            }
        );
    }
}

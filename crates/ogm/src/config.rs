//! Grid and sensor-model configuration (serde, `deny_unknown_fields`, documented defaults).

use serde::{Deserialize, Serialize};

/// Errors from validating a configuration: which field, which value, what is wrong.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ConfigError {
    /// A field holds a value outside its allowed range.
    #[error("invalid {field} = {value}: {reason}")]
    Invalid {
        /// The field name as written in the config file.
        field: &'static str,
        /// The offending value.
        value: f64,
        /// What the value must satisfy.
        reason: &'static str,
    },
}

fn check(field: &'static str, value: f64, ok: bool, reason: &'static str) -> Result<(), ConfigError> {
    if ok {
        Ok(())
    } else {
        Err(ConfigError::Invalid { field, value, reason })
    }
}

/// Log-odds of a probability, computed exactly as OctoMap does: `(float) log(p / (1 - p))`.
pub fn logodds(p: f64) -> f32 {
    (p / (1.0 - p)).ln() as f32
}

/// Probability of a log-odds value: `1 - 1 / (1 + exp(l))` (octomap_utils.h).
pub fn probability(logodds: f32) -> f64 {
    1.0 - 1.0 / (1.0 + f64::from(logodds).exp())
}

/// Smallest and largest cell size accepted by [`GridConfig::validate`] (metres).
pub const MIN_RESOLUTION_M: f64 = 0.005;
/// Largest cell size accepted by [`GridConfig::validate`] (metres).
pub const MAX_RESOLUTION_M: f64 = 1.0;

/// Occupancy grid parameters. The defaults are OctoMap's `OcTree` defaults
/// (`AbstractOccupancyOcTree` constructor) at 5 cm cells.
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
#[serde(default, deny_unknown_fields)]
pub struct GridConfig {
    /// Cell edge length in metres. Default 0.05. Accepted: 0.005 to 1.0 (2 cm to 20 cm are the tested range).
    pub resolution_m: f64,
    /// Probability of a cell being occupied given a hit (laser/OctoMap model). Default 0.7 (log-odds +0.847).
    pub prob_hit: f64,
    /// Probability of a cell being occupied given a miss (laser/OctoMap model). Default 0.4 (log-odds -0.405).
    pub prob_miss: f64,
    /// Lower clamp of every cell's occupancy probability. Default 0.1192 (log-odds -2.0).
    pub clamp_min: f64,
    /// Upper clamp of every cell's occupancy probability. Default 0.971 (log-odds +3.51).
    pub clamp_max: f64,
    /// A known cell is occupied iff its probability >= this (log-odds >= its log-odds). Default 0.5 (log-odds 0).
    pub occupied_thresh: f64,
}

impl Default for GridConfig {
    fn default() -> Self {
        Self {
            resolution_m: 0.05,
            prob_hit: 0.7,
            prob_miss: 0.4,
            clamp_min: 0.1192,
            clamp_max: 0.971,
            occupied_thresh: 0.5,
        }
    }
}

impl GridConfig {
    /// The OctoMap defaults at the given resolution.
    pub fn with_resolution(resolution_m: f64) -> Self {
        Self {
            resolution_m,
            ..Self::default()
        }
    }

    /// Checks every field; the error names the first bad one.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let r = self.resolution_m;
        check(
            "resolution_m",
            r,
            r.is_finite() && (MIN_RESOLUTION_M..=MAX_RESOLUTION_M).contains(&r),
            "must be within 0.005..=1.0 m",
        )?;
        let open = |p: f64| p.is_finite() && p > 0.0 && p < 1.0;
        check(
            "prob_hit",
            self.prob_hit,
            open(self.prob_hit) && self.prob_hit > 0.5,
            "must be in (0.5, 1)",
        )?;
        check(
            "prob_miss",
            self.prob_miss,
            open(self.prob_miss) && self.prob_miss < 0.5,
            "must be in (0, 0.5)",
        )?;
        check(
            "occupied_thresh",
            self.occupied_thresh,
            open(self.occupied_thresh),
            "must be in (0, 1)",
        )?;
        check(
            "clamp_min",
            self.clamp_min,
            open(self.clamp_min) && self.clamp_min < self.occupied_thresh,
            "must be in (0, occupied_thresh)",
        )?;
        check(
            "clamp_max",
            self.clamp_max,
            open(self.clamp_max) && self.clamp_max > self.occupied_thresh,
            "must be in (occupied_thresh, 1)",
        )?;
        Ok(())
    }
}

/// Which inverse sensor model the daemon feeds scans through (chosen by preset).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum SensorModel {
    /// Laser-style OctoMap `insertPointCloud` semantics ([`crate::OccupancyGrid::insert_scan_octomap`]);
    /// the `thesis` preset.
    Octomap,
    /// Radar inverse sensor model ([`crate::OccupancyGrid::insert_radar_scan`]); the default.
    #[default]
    Radar,
}

/// Parameters of the radar inverse sensor model, one by one. Defaults suit a TI AWR1843 with 2 TX
/// (14.5 degree azimuth resolution, 4 cm range resolution) indoors.
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
#[serde(default, deny_unknown_fields)]
pub struct RadarModelConfig {
    /// Detections farther than this are not mapped as occupied; their ray still clears (within the other
    /// bounds below). Default 10.0 m.
    pub max_range_m: f32,
    /// Detections nearer than this are ignored entirely (antenna leakage, robot body). Default 0.15 m.
    pub min_range_m: f32,
    /// Azimuth resolution of the array (full width at half maximum of the beam), radians.
    /// Default 14.5 degrees (0.2531 rad), the AWR1843 with 2 TX / 4 RX. The Gaussian azimuth sigma is
    /// `azimuth_resolution_rad / 2.3548`.
    pub azimuth_resolution_rad: f32,
    /// How precisely a detection's azimuth is known, as a fraction of the Gaussian beam sigma
    /// (`azimuth_resolution_rad / 2.3548`). The resolution says how far apart two targets must be to be told
    /// apart, not how well one target is located: the TI demo takes the peak of a 64-point angle FFT over the
    /// 8 virtual channels, so a dominant scatterer's azimuth is quantised to 2/64 in sin(az) (1.8 degrees at
    /// boresight, 0.3 of the 6.2 degree sigma) and, above ~10 dB SNR, noise moves the peak by well under a
    /// bin. Smearing each hit over the full beam paints arcs that cross a wall seen at a grazing angle (the
    /// "fishbone"); at 0.3 the map of thesis_hallway goes from F1 0.42 to 0.59 (`radarmap eval`). Default 0.3.
    pub azimuth_accuracy_ratio: f32,
    /// A hit is spread over +-this many azimuth sigmas. Default 1.5.
    pub azimuth_spread_sigmas: f32,
    /// Range standard deviation, metres. Default 0.04 (the thesis config's range resolution).
    pub range_sigma_m: f32,
    /// A hit is spread over +-this many range sigmas (at least half a cell). Default 1.0.
    pub range_spread_sigmas: f32,
    /// Occupancy probability of a full-weight hit at the centre of the beam (SNR at or above `snr_full_db`).
    /// Off-centre cells get `logodds(prob_hit) * weight`, weight = Gaussian in azimuth and range. Default 0.6:
    /// one detection alone stays below map_saver's 0.65 (unknown in the PGM); two that agree make the cell
    /// occupied.
    pub prob_hit: f64,
    /// Occupancy probability of a cleared cell (full SNR weight). Closer to 0.5 than a laser's 0.4 because a
    /// radar ray's free space is weak evidence. Default 0.45.
    pub prob_miss: f64,
    /// Detections below this SNR are dropped (neither hit nor clearing). Default 6 dB.
    pub snr_min_db: f32,
    /// SNR at and above which a detection has full weight; the weight rises linearly from 0 at
    /// `snr_min_db`. Default 20 dB.
    pub snr_full_db: f32,
    /// A cell with occupancy probability >= this is "confidently occupied": clearing rays stop before it,
    /// and a detection lying behind it on its ray is a multipath ghost. Default 0.85 (log-odds 1.73).
    pub confident_prob: f64,
    /// A detection is a ghost only if the confidently occupied cell on its ray is nearer than
    /// `range - ghost_margin_m` (so a wall does not shadow its own detections). Default 0.2 m.
    pub ghost_margin_m: f32,
    /// Clearing stops this far before the detection's range spread (plus the lateral uncertainty term
    /// `range * sin(sigma_az)`). Default 0.1 m.
    pub clear_margin_m: f32,
    /// Free space is cleared only out to the range where the beam's 1-sigma lateral spread
    /// `range * tan(beam_sigma_rad)` reaches this. Default 0.6 m (5.6 m at 14.5 degrees).
    pub clear_max_lateral_m: f32,
    /// Detections are marked occupied only out to the range where the beam's 1-sigma lateral spread
    /// `range * tan(beam_sigma_rad)` reaches this (farther ones only clear, like points beyond `max_range_m`): a
    /// far detection smears over so many cells that it would paint arcs across open space long before the
    /// robot gets close enough to clear them. Default 0.6 m (5.6 m at 14.5 degrees).
    pub hit_max_lateral_m: f32,
    /// Narrowing where repeated hits agree: each cell of a hit's patch has its weight multiplied by
    /// `(p / p_max) ^ attribution_exponent`, where p is the cell's current occupancy probability (0.5 if
    /// unknown) and p_max the largest in the patch: the hit goes to the obstacle already mapped, not to known
    /// free space. 0 disables it. Default 4.0 (precision 0.49 -> 0.55 on thesis_hallway over 2.0).
    pub attribution_exponent: f32,
    /// Arc cells whose weight falls below this get no update. Default 0.05.
    pub min_weight: f32,
    /// Hits farther than this have their weight scaled by `hit_range_ref_m / range`: the patch of a far hit
    /// covers proportionally more cells, and an unscaled far hit would outweigh a near one. 0 disables it.
    /// Default 0 (off).
    pub hit_range_ref_m: f32,
    /// A detection behind a cell at least this probably occupied (on its ray, nearer than
    /// `range - ghost_margin_m`) is a multipath ghost; unset = `confident_prob`. A lower value catches more
    /// mirror ghosts behind walls seen only briefly (a metal wall returns only near normal incidence, so
    /// most of it is never confidently mapped) at the cost of real targets seen through thin walls.
    pub ghost_block_prob: Option<f64>,
    /// A detection less than this far behind the first confidently occupied cell on its ray (see
    /// `ghost_block_prob`) is a ghost only when that cell is at least `ghost_near_block_prob` occupied, m
    /// (0 = every confident cell blocks). Returns through a near face come from just behind it: the far
    /// face of a desk or a box, a wall close behind a partition (wood, drywall and plastic let most of the
    /// power through), while a mirror image lies at least the distance between two reflectors behind the
    /// mirror (a corridor's or a room's width). Default 0 (off). Measured (`crates/ogm/NOTES.md`, session
    /// 6): 0.75 m gives +0.014 to +0.024 F1 at 5 cm cells on four of seven simulated worlds (within 0.003
    /// on the others), but at 2 cm it costs a corridor driven out and back 0.05-0.08 (the returns it lets
    /// in pull the scan match).
    pub ghost_near_m: f32,
    /// See `ghost_near_m`. Default 0.97: just below the default upper clamp (0.971), i.e. a cell the map has
    /// hit to the clamp. With a lower `clamp_max` no cell reaches it and nothing just behind a wall blocks.
    pub ghost_near_block_prob: f64,
    /// A detection at least this strong, dB, shadows the beam behind it within the same scan: a detection
    /// farther by more than `ghost_margin_m`, within a quarter of `azimuth_resolution_rad` of its azimuth,
    /// is a multipath ghost (the echo that bounced off that strong, specular surface) even before the map
    /// knows the surface. Unset (or above any SNR, e.g. 200 in a TOML file, which cannot say "unset") = off.
    /// Default 44 dB: in the simulated radar only a metal glint within a few metres is that strong, and
    /// weak reflectors (plastic, drywall) stay far below it, so returns seen through them are kept; in the
    /// real AWR1843 capture of `shared/fixtures` 0.7 % of the detections beyond 0.5 m reach it (99th
    /// percentile 43.1 dB), none in the dynmer1 capture (max 32 dB). 38 dB catches more mirror images in a
    /// metal room and costs a little elsewhere (see the ogm NOTES). The value follows the board's SNR scale:
    /// check it against your own captures.
    pub shadow_snr_db: Option<f32>,
    /// Second-trip echoes within one scan, dB: a detection at twice the range of another (within
    /// `3 * range_sigma_m`), within a quarter of `azimuth_resolution_rad` of its azimuth, and at least this
    /// much weaker, is the echo of that target that bounced off the radar board and went out again
    /// (radar -> plate -> board -> plate -> radar: the same direction, twice the path). It marks nothing
    /// and clears only up to the target. Needs nothing in the map, so it works on the first frame of a
    /// metal box's wall, which the map-based test of `mirror_depth_m` cannot. Unset (200 in a TOML file) =
    /// off. Default 6 dB: the board's re-reflection loses 6-16 dB and the doubled path 12 dB more; in the
    /// simulated sensor family it catches 45-70 % of the second-trip echoes and 0.3-0.7 % of the direct
    /// returns (a real target at twice the range of a stronger one in the same beam).
    pub second_trip_drop_db: Option<f32>,
    /// Known cells within this distance of a *moving* detection are cleared by
    /// [`OccupancyGrid::clear_around_movers`](crate::OccupancyGrid::clear_around_movers), m (0 = off): where
    /// a person walks now there is no wall, so what a person left while standing still (or crossing the
    /// beam, when their Doppler is that of a static target) goes when they walk on. Default 0.2 m (the
    /// radius of a person; their detections fall on their near side). A moving detection only clears, it
    /// never marks anything occupied.
    pub mover_clear_radius_m: f32,
    /// Occupancy probability of that clearing, per scan and cell. Default 0.3 (log-odds −0.85: about four
    /// frames of a walking person undo a cell a standing person filled to the clamp).
    pub mover_clear_prob: f64,
    /// Mirror images (the geometry of a two-bounce path), m; 0 = off. A detection that lies behind an
    /// occupied cell (at least `mirror_prob`) on its ray, by more than `2 * range_sigma_m` and at most this
    /// much, is the mirror image of a surface in front of that wall when its reflection across the wall's
    /// local line (fitted to the occupied cells around the crossing) lands on an occupied cell: the path
    /// radar -> wall -> that surface -> back unfolds to exactly that point. It marks nothing and clears
    /// only up to the wall. This is what doubles the end wall of a corridor (the corner's second bounce
    /// lies a few tens of cm behind it) and the short walls of a metal box; a real return from behind a thin
    /// wall is kept unless its mirror position happens to be occupied. With the test on, a detection at
    /// twice the range of such a cell on its ray (within `2 * range_sigma_m`, at least 2 cells) is a
    /// second-trip echo (radar -> plate -> board -> plate -> radar) at any depth. Default 0.5 m, chosen on
    /// the sensor-model ensemble of `radarmap eval --ensemble` (crates/daemon/NOTES.md, issue 19: mean F1
    /// +0.00 to +0.01 on five worlds, worst member +0.00 to +0.04 but -0.02 on the L corridor).
    pub mirror_depth_m: f32,
    /// See `mirror_depth_m`: the occupancy probability of the wall cell and of the mirrored position.
    /// Default 0.7.
    pub mirror_prob: f64,
}

impl Default for RadarModelConfig {
    fn default() -> Self {
        Self {
            max_range_m: 10.0,
            min_range_m: 0.15,
            azimuth_resolution_rad: 14.5_f32.to_radians(),
            azimuth_accuracy_ratio: 0.3,
            azimuth_spread_sigmas: 1.5,
            range_sigma_m: 0.04,
            range_spread_sigmas: 1.0,
            prob_hit: 0.6,
            prob_miss: 0.45,
            snr_min_db: 6.0,
            snr_full_db: 20.0,
            confident_prob: 0.85,
            ghost_margin_m: 0.2,
            clear_margin_m: 0.1,
            clear_max_lateral_m: 0.6,
            hit_max_lateral_m: 0.6,
            attribution_exponent: 4.0,
            min_weight: 0.05,
            hit_range_ref_m: 0.0,
            ghost_block_prob: None,
            ghost_near_m: 0.0,
            ghost_near_block_prob: 0.97,
            shadow_snr_db: Some(44.0),
            second_trip_drop_db: Some(6.0),
            mirror_depth_m: 0.5,
            mirror_prob: 0.7,
            mover_clear_radius_m: 0.2,
            mover_clear_prob: 0.3,
        }
    }
}

impl RadarModelConfig {
    /// Gaussian standard deviation of the beam: the resolution (FWHM) / 2.3548.
    pub fn beam_sigma_rad(&self) -> f32 {
        self.azimuth_resolution_rad / 2.354_82
    }

    /// Gaussian azimuth standard deviation of one detection: [`Self::beam_sigma_rad`] times
    /// `azimuth_accuracy_ratio`.
    pub fn azimuth_sigma_rad(&self) -> f32 {
        self.azimuth_resolution_rad / 2.354_82 * self.azimuth_accuracy_ratio
    }

    /// Checks every field; the error names the first bad one.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let pos = |v: f32| v.is_finite() && v > 0.0;
        let nonneg = |v: f32| v.is_finite() && v >= 0.0;
        let f = f64::from;
        check(
            "max_range_m",
            f(self.max_range_m),
            pos(self.max_range_m),
            "must be > 0",
        )?;
        check(
            "min_range_m",
            f(self.min_range_m),
            nonneg(self.min_range_m) && self.min_range_m < self.max_range_m,
            "must be in [0, max_range_m)",
        )?;
        check(
            "azimuth_resolution_rad",
            f(self.azimuth_resolution_rad),
            pos(self.azimuth_resolution_rad) && self.azimuth_resolution_rad < 1.5,
            "must be in (0, 1.5) rad",
        )?;
        check(
            "azimuth_accuracy_ratio",
            f(self.azimuth_accuracy_ratio),
            pos(self.azimuth_accuracy_ratio) && self.azimuth_accuracy_ratio <= 1.0,
            "must be in (0, 1]",
        )?;
        check(
            "azimuth_spread_sigmas",
            f(self.azimuth_spread_sigmas),
            nonneg(self.azimuth_spread_sigmas) && self.azimuth_spread_sigmas <= 4.0,
            "must be in [0, 4]",
        )?;
        check(
            "range_sigma_m",
            f(self.range_sigma_m),
            pos(self.range_sigma_m),
            "must be > 0",
        )?;
        check(
            "range_spread_sigmas",
            f(self.range_spread_sigmas),
            nonneg(self.range_spread_sigmas) && self.range_spread_sigmas <= 4.0,
            "must be in [0, 4]",
        )?;
        let open = |p: f64| p.is_finite() && p > 0.0 && p < 1.0;
        check(
            "prob_hit",
            self.prob_hit,
            open(self.prob_hit) && self.prob_hit > 0.5,
            "must be in (0.5, 1)",
        )?;
        check(
            "prob_miss",
            self.prob_miss,
            open(self.prob_miss) && self.prob_miss <= 0.5,
            "must be in (0, 0.5]",
        )?;
        check(
            "snr_min_db",
            f(self.snr_min_db),
            self.snr_min_db.is_finite(),
            "must be finite",
        )?;
        check(
            "snr_full_db",
            f(self.snr_full_db),
            self.snr_full_db.is_finite() && self.snr_full_db > self.snr_min_db,
            "must be finite and > snr_min_db",
        )?;
        check(
            "confident_prob",
            self.confident_prob,
            open(self.confident_prob) && self.confident_prob > 0.5,
            "must be in (0.5, 1)",
        )?;
        check(
            "ghost_margin_m",
            f(self.ghost_margin_m),
            nonneg(self.ghost_margin_m),
            "must be >= 0",
        )?;
        check(
            "clear_margin_m",
            f(self.clear_margin_m),
            nonneg(self.clear_margin_m),
            "must be >= 0",
        )?;
        check(
            "clear_max_lateral_m",
            f(self.clear_max_lateral_m),
            nonneg(self.clear_max_lateral_m),
            "must be >= 0",
        )?;
        check(
            "hit_max_lateral_m",
            f(self.hit_max_lateral_m),
            pos(self.hit_max_lateral_m),
            "must be > 0",
        )?;
        check(
            "attribution_exponent",
            f(self.attribution_exponent),
            nonneg(self.attribution_exponent) && self.attribution_exponent <= 8.0,
            "must be in [0, 8]",
        )?;
        check(
            "min_weight",
            f(self.min_weight),
            nonneg(self.min_weight) && self.min_weight < 1.0,
            "must be in [0, 1)",
        )?;
        if let Some(p) = self.ghost_block_prob {
            check("ghost_block_prob", p, open(p) && p > 0.5, "must be in (0.5, 1)")?;
        }
        check(
            "ghost_near_m",
            f(self.ghost_near_m),
            nonneg(self.ghost_near_m) && self.ghost_near_m <= 100.0,
            "must be in [0, 100]",
        )?;
        check(
            "ghost_near_block_prob",
            self.ghost_near_block_prob,
            open(self.ghost_near_block_prob) && self.ghost_near_block_prob > 0.5,
            "must be in (0.5, 1)",
        )?;
        check(
            "mirror_depth_m",
            f(self.mirror_depth_m),
            nonneg(self.mirror_depth_m) && self.mirror_depth_m <= 100.0,
            "must be in [0, 100]",
        )?;
        check(
            "mirror_prob",
            self.mirror_prob,
            open(self.mirror_prob) && self.mirror_prob > 0.5,
            "must be in (0.5, 1)",
        )?;
        if let Some(v) = self.shadow_snr_db {
            check("shadow_snr_db", f(v), v.is_finite(), "must be finite")?;
        }
        if let Some(v) = self.second_trip_drop_db {
            check("second_trip_drop_db", f(v), v.is_finite(), "must be finite")?;
        }
        check(
            "hit_range_ref_m",
            f(self.hit_range_ref_m),
            nonneg(self.hit_range_ref_m),
            "must be >= 0",
        )?;
        check(
            "mover_clear_radius_m",
            f(self.mover_clear_radius_m),
            nonneg(self.mover_clear_radius_m) && self.mover_clear_radius_m <= 2.0,
            "must be in [0, 2]",
        )?;
        check(
            "mover_clear_prob",
            self.mover_clear_prob,
            open(self.mover_clear_prob) && self.mover_clear_prob < 0.5,
            "must be in (0, 0.5)",
        )?;
        Ok(())
    }
}

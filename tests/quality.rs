//! Map quality regression (issue 11): a short seeded evaluation of `thesis_hallway` (one seed, 5 cm cells)
//! through the full core, scored against ground truth.

use radarmap::config::Preset;
use radarmap::eval;

/// Just under what the default preset reaches on thesis_hallway, seed 1, 5 cm with the nominal sensor model
/// (0.776; crates/daemon/NOTES.md, issue 19 session 15). The online boresight estimate took it to 0.812 (it read
/// -0.86° from the divider close on the left) until frames whose inliers sit on one side were left out of it
/// (0.842). The angle calibration that replaced it (chosen on the sensor-model ensemble, where this world went
/// from 0.780 / 0.667 to 0.793 / 0.713) reads -1.9° here after 5 s of the 6 m run, from the same divider and
/// boxes on one side (their height shortens their Doppler on that side only), and -0.14° by 30 s: the nominal
/// radar has no angle error, and the map's start is drawn turned.
const DEFAULT_F1_FLOOR: f64 = 0.76;
/// Issue 11's margin over the thesis preset (reached there: 0.849 - 0.514 = 0.33).
const MIN_F1_MARGIN: f64 = 0.25;
/// Issue 11's targets for the default preset: ghosts, free cells on walls, ATE per distance travelled
/// (reached there: 0.003, 0.008, 0.71 %).
const MAX_GHOST_RATIO: f64 = 0.05;
const MAX_FREE_ON_WALL: f64 = 0.02;
const MAX_ATE_PER_DISTANCE: f64 = 0.02;

#[test]
fn default_preset_f1_on_thesis_hallway_holds_and_beats_thesis() {
    let world = sim::world::World::builtin("thesis_hallway").unwrap();
    let run = eval::generate(&world, 1).unwrap();
    let opts = sim::score::ScoreOptions::default();
    let score = |preset| {
        let m = eval::map_run(&world, &run, preset, 0.05).unwrap();
        assert!(m.radar_frames > 100, "too few frames: {}", m.radar_frames);
        sim::score::score_run(&m.map, &world, &run.truth, Some(&m.estimate), &opts).unwrap()
    };
    let default = score(Preset::Default);
    let thesis = score(Preset::Thesis);
    eprintln!("default: {default:?}\nthesis: {thesis:?}");
    assert!(
        default.f1 >= DEFAULT_F1_FLOOR,
        "default F1 {:.3} < floor {DEFAULT_F1_FLOOR}",
        default.f1
    );
    assert!(
        default.f1 - thesis.f1 >= MIN_F1_MARGIN,
        "default F1 {:.3} does not beat thesis F1 {:.3} by {MIN_F1_MARGIN}",
        default.f1,
        thesis.f1
    );
    assert!(
        default.ghost_ratio <= MAX_GHOST_RATIO,
        "ghost ratio {:.3}",
        default.ghost_ratio
    );
    assert!(
        default.free_on_wall_ratio <= MAX_FREE_ON_WALL,
        "free on wall {:.3}",
        default.free_on_wall_ratio
    );
    let ate_ratio = default.ate_rmse_m.unwrap_or(f64::MAX) / default.distance_m.max(1e-9);
    assert!(ate_ratio <= MAX_ATE_PER_DISTANCE, "ATE / distance {ate_ratio:.4}");
    // The thesis's failure modes stay visible: laser-model free rays through the walls, and drift.
    assert!(
        default.free_on_wall_ratio * 2.0 < thesis.free_on_wall_ratio,
        "free cells on walls: default {:.3}, thesis {:.3}",
        default.free_on_wall_ratio,
        thesis.free_on_wall_ratio
    );
    let (d_ate, t_ate) = (
        default.ate_rmse_m.unwrap_or(f64::MAX),
        thesis.ate_rmse_m.unwrap_or(0.0),
    );
    assert!(
        d_ate * 2.0 < t_ate,
        "ATE: default {d_ate:.3} m, thesis {t_ate:.3} m"
    );
}

#[test]
fn side_by_side_picture_is_written_for_each_world() {
    let dir = tempfile::tempdir().unwrap();
    let opts = eval::EvalOptions {
        worlds: vec!["thesis_box".into()],
        presets: vec![Preset::Default],
        resolutions_m: vec![0.1],
        seeds: 1,
        out: Some(dir.path().to_path_buf()),
        radar_cfg_text: None,
        ensemble: 0,
        family_seed: 1,
        calibrated_on: None,
        from_true_pose: false,
    };
    let report = eval::run(&opts).unwrap();
    assert_eq!(report.rows.len(), 1);
    assert_eq!(report.pictures, vec![dir.path().join("thesis_box.png")]);
    let md = std::fs::read_to_string(dir.path().join("eval.md")).unwrap();
    assert!(md.contains("| thesis_box | default | 10 |"), "{md}");
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("eval.json")).unwrap()).unwrap();
    assert_eq!(json["rows"][0]["preset"], "default");
    let decoder = png::Decoder::new(std::io::BufReader::new(
        std::fs::File::open(dir.path().join("thesis_box.png")).unwrap(),
    ));
    let reader = decoder.read_info().unwrap();
    let info = reader.info();
    // two panels (truth | default) with a gap: wider than tall for a square box
    assert!(info.width > info.height, "{}x{}", info.width, info.height);
}

/// `--ensemble 2`: two sensor models, each with its own F1; the table, the JSON with the members, the
/// summary chart and the per-world picture are written.
#[test]
fn ensemble_reports_mean_worst_and_spread_over_sensor_models() {
    let dir = tempfile::tempdir().unwrap();
    let opts = eval::EvalOptions {
        worlds: vec!["thesis_box".into()],
        presets: vec![Preset::Default],
        resolutions_m: vec![0.1],
        seeds: 1,
        out: Some(dir.path().to_path_buf()),
        ensemble: 2,
        family_seed: 1,
        radar_cfg_text: None,
        calibrated_on: None,
        from_true_pose: false,
    };
    let report = eval::run(&opts).unwrap();
    assert_eq!(report.ensemble.len(), 1);
    let e = &report.ensemble[0];
    assert_eq!(e.member_f1.len(), 2);
    assert_ne!(
        e.member_f1[0], e.member_f1[1],
        "the two sensor models map differently"
    );
    assert!(e.f1.worst <= e.f1.mean && e.f1.mean <= e.f1.best);
    assert!(e.f1.worst == e.member_f1[0].min(e.member_f1[1]));
    assert!(e.ghost_ratio.worst >= e.ghost_ratio.mean);
    let md = std::fs::read_to_string(dir.path().join("ensemble.md")).unwrap();
    assert!(md.contains("| thesis_box | default | 10 | 2 x 1 |"), "{md}");
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("ensemble.json")).unwrap()).unwrap();
    assert_eq!(json["members"].as_array().map(Vec::len), Some(2));
    // serde_json without `float_roundtrip` parses a float to within one unit in the last place.
    let worst_read = json["ensemble"][0]["f1"]["worst"].as_f64().unwrap_or(f64::NAN);
    assert!(
        (worst_read - e.f1.worst).abs() <= 4.0 * f64::EPSILON,
        "{worst_read} {}",
        e.f1.worst
    );
    for f in ["ensemble.png", "thesis_box_ensemble.png"] {
        let decoder = png::Decoder::new(std::io::BufReader::new(
            std::fs::File::open(dir.path().join(f)).unwrap(),
        ));
        assert!(decoder.read_info().is_ok(), "{f}");
    }

    // --calibrated-on: each model first drives the hallway, and the box's runs start from what that run
    // learnt (the box never drives straight, so its own runs learn nothing): said in the table.
    let dir2 = tempfile::tempdir().unwrap();
    let calibrated = eval::run(&eval::EvalOptions {
        out: Some(dir2.path().to_path_buf()),
        calibrated_on: Some("thesis_hallway".into()),
        ..opts.clone()
    })
    .unwrap();
    assert_eq!(calibrated.calibrated_on.as_deref(), Some("thesis_hallway"));
    assert_ne!(
        calibrated.ensemble[0].member_f1, e.member_f1,
        "a calibrated board maps the box differently"
    );
    let md = std::fs::read_to_string(dir2.path().join("ensemble.md")).unwrap();
    assert!(
        md.starts_with("Every run started from the angle calibration"),
        "{md}"
    );
    // Without an ensemble it is refused, not ignored.
    assert!(matches!(
        eval::run(&eval::EvalOptions {
            ensemble: 0,
            calibrated_on: Some("thesis_hallway".into()),
            ..opts
        }),
        Err(eval::EvalError::CalibratedOnNeedsEnsemble)
    ));
}

/// Floor clutter seen twice along a path driven out and back is not mapped: no occupied cell of the saved
/// map lies on the robot's own path (`mapping.footprint_radius_m`). Without the footprint rule the clutter
/// becomes a wall down the corridor (corridor_doors, seed 2: seed 4 was the case until the angle calibration
/// of issue 19 session 15, which draws its clutter elsewhere; seeds 1-7 with the footprint rule: 0 cells on
/// the path but seed 5's 2, with or without the calibration).
#[test]
fn nothing_is_mapped_where_the_robot_drove() {
    let world = sim::world::World::builtin("corridor_doors").unwrap();
    let run = eval::generate(&world, 2).unwrap();
    let on_path = |footprint_radius_m: f64| {
        let mut config = radarmap::demo::demo_config(&world, Preset::Default, 0.05);
        config.mapping.footprint_radius_m = footprint_radius_m;
        let m = eval::map_run_with(&run, config, radarmap::demo::DEMO_RADAR_CFG).unwrap();
        let map = &m.map;
        let mut n = 0;
        for (i, &v) in map.data.iter().enumerate() {
            if v < 65 {
                continue;
            }
            let (cx, cy) = (i % map.width as usize, i / map.width as usize);
            let x = map.origin_x_m + (cx as f64 + 0.5) * map.resolution_m;
            let y = map.origin_y_m + (cy as f64 + 0.5) * map.resolution_m;
            if run.truth.iter().any(|p| (p.x_m - x).hypot(p.y_m - y) < 0.06) {
                n += 1;
            }
        }
        n
    };
    let (with, without) = (on_path(0.1), on_path(0.0));
    eprintln!("occupied cells on the path: {with} with the footprint, {without} without");
    assert_eq!(with, 0);
    // 11 cells (seed 4) when the rule was written; 4 after the firmware-exact simulator (no point on the
    // outermost angle bin, SNR capped) and the mirror-image test removed some of that clutter by other means;
    // seed 2: 14.
    assert!(
        without >= 3,
        "the case the rule is for: {without} (seed 2: 14 since issue 19 session 15)"
    );
}

/// A board turned 1° clockwise on the robot whose array also has a phase gradient across its eight azimuth
/// channels (3° per channel: every reported sin(azimuth) 1/60 too far right).
fn turned_board() -> sim::radar::RadarModel {
    sim::radar::RadarModel {
        azimuth_bias_deg: 1.0,
        channel_phase_error_deg: (0..8).map(|n| 3.0 * f64::from(n)).collect(),
        ..sim::radar::RadarModel::default()
    }
}

/// A radar whose detections are turned from what the config says (a board mounted by hand, and an array
/// whose channel phases are uncalibrated: the sim adds the bias to every target's azimuth and the phase errors
/// to its channels before the angle FFT): the online angle calibration finds the shift from the two sides'
/// Doppler and the no-slip constraint, and the lab's map and trajectory are better for it than with the
/// calibration off.
#[test]
fn a_radar_turned_from_its_configured_yaw_is_found_and_corrected() {
    // A board turned 1° clockwise on the robot whose array also has a phase gradient across its eight
    // azimuth channels (3° per channel: every reported sin(azimuth) 1/60 too far right): its detections are
    // 2° off at the boresight and 2.4° at 50°. The truth is what the simulator's angle FFT reports for a
    // lone target, bin by bin.
    let world = sim::world::World::builtin("lab").unwrap();
    let model = turned_board();
    let mut radar = sim::radar::RadarSim::new(
        sim::radar::RadarConfig::from_cfg_str(radarmap::demo::DEMO_RADAR_CFG).unwrap(),
        1,
    );
    radar.model = model.clone();
    let truth: Vec<[f64; 2]> = radar
        .azimuth_bin_truth()
        .into_iter()
        .map(|(a, b)| [a, b])
        .collect();
    let true_correction_deg = radarmap::core::table_wx(&truth, 0.0).asin().to_degrees();
    let opts = sim::offline::OfflineOptions {
        seed: 1,
        cfg_text: radarmap::demo::DEMO_RADAR_CFG.to_string(),
        model,
        ..sim::offline::OfflineOptions::default()
    };
    let run = sim::offline::generate(&world, &opts).unwrap();
    let score_opts = sim::score::ScoreOptions::default();
    let map = |enabled: bool| {
        let mut config = radarmap::demo::demo_config(&world, Preset::Default, 0.05);
        config.azimuth_calibration.enabled = enabled;
        let m = eval::map_run_with(&run, config, radarmap::demo::DEMO_RADAR_CFG).unwrap();
        let s = sim::score::score_run(&m.map, &world, &run.truth, Some(&m.estimate), &score_opts).unwrap();
        // the correction at the boresight, degrees (TI sign: positive turns a detection to the right)
        (m.azimuth_state.correction_at_boresight_deg(), s)
    };
    let (correction_deg, on) = map(true);
    let (off_correction_deg, off) = map(false);
    eprintln!("correction {correction_deg:+.3}° (truth {true_correction_deg:+.3}°); on {on:?}\noff {off:?}");
    assert!(
        true_correction_deg < -1.5,
        "the board's error {true_correction_deg}°"
    );
    assert_eq!(off_correction_deg, 0.0);
    assert!(
        (correction_deg - true_correction_deg).abs() < 0.4,
        "angle correction {correction_deg:+.3}° at the boresight for a true {true_correction_deg:+.3}°"
    );
    assert!(
        on.f1 > off.f1 + 0.05,
        "F1 with the estimate {:.3} not above without {:.3}",
        on.f1,
        off.f1
    );
    let ate = |s: &sim::score::Scores| s.ate_rmse_m.unwrap_or(f64::MAX);
    assert!(
        ate(&on) < ate(&off),
        "ATE on {:.3} m, off {:.3} m",
        ate(&on),
        ate(&off)
    );
}

#[test]
fn a_board_that_starts_from_its_saved_calibration_maps_better_than_its_first_run() {
    // The same board as above (1° turned, a 3°-per-channel phase gradient), on the hallway: its first run
    // starts from nothing; the daemon saves what it learnt (radar.calibration_file), and the next run, on
    // the same board, starts from that.
    let world = sim::world::World::builtin("thesis_hallway").unwrap();
    let model = turned_board();
    let run = |seed: u64| {
        let opts = sim::offline::OfflineOptions {
            seed,
            cfg_text: radarmap::demo::DEMO_RADAR_CFG.to_string(),
            model: model.clone(),
            ..sim::offline::OfflineOptions::default()
        };
        sim::offline::generate(&world, &opts).unwrap()
    };
    let config = || radarmap::demo::demo_config(&world, Preset::Default, 0.05);
    let score_opts = sim::score::ScoreOptions::default();
    let first = eval::map_run_with(&run(1), config(), radarmap::demo::DEMO_RADAR_CFG).unwrap();
    let second_run = run(2);
    let fresh = eval::map_run_with(&second_run, config(), radarmap::demo::DEMO_RADAR_CFG).unwrap();
    let saved = eval::map_run_from_saved(
        &second_run,
        config(),
        radarmap::demo::DEMO_RADAR_CFG,
        &first.azimuth_state,
    )
    .unwrap();
    let f1 = |m: &eval::MapRun| {
        sim::score::score_run(&m.map, &world, &second_run.truth, Some(&m.estimate), &score_opts)
            .unwrap()
            .f1
    };
    let deg = |m: &eval::MapRun| m.azimuth_state.correction_at_boresight_deg();
    eprintln!(
        "first run ends at {:+.2}°; second from nothing: F1 {:.3} ({:+.2}°), from the saved: F1 {:.3} ({:+.2}°)",
        deg(&first),
        f1(&fresh),
        deg(&fresh),
        f1(&saved),
        deg(&saved)
    );
    assert!(deg(&first) < -1.0, "the first run learnt {:+.2}°", deg(&first));
    assert!(
        saved.azimuth_state.frames_used > first.azimuth_state.frames_used,
        "the second run goes on from the first's frames"
    );
    assert!(
        f1(&saved) > f1(&fresh) + 0.02,
        "F1 from the saved calibration {:.3}, from nothing {:.3}",
        f1(&saved),
        f1(&fresh)
    );
}

/// The heading error at the far end of the long corridor's first leg (its truth drives along +x).
fn far_end_heading_error_deg(m: &eval::MapRun, run: &sim::offline::OfflineRun) -> f64 {
    let far = m
        .estimate
        .iter()
        .filter(|e| {
            sim::score::truth_at(&run.truth, e.t_s).is_some_and(|t| t.x_m > 14.0 && t.yaw_rad.abs() < 0.01)
        })
        .filter_map(|e| {
            let t = sim::score::truth_at(&run.truth, e.t_s)?;
            Some(sim::world::wrap_angle(e.yaw_rad - t.yaw_rad).to_degrees())
        })
        .collect::<Vec<_>>();
    assert!(!far.is_empty(), "the run never reached the far end");
    far.iter().sum::<f64>() / far.len() as f64
}

/// The angle calibration moves most in a run's first seconds (from nothing to the board's 2°). A scan turned
/// by the calibration in use and matched against the cells drawn with the one before reads the difference
/// as the robot's heading; in a corridor nothing else corrects it, and the walls at the far end are drawn to
/// the side. With `azimuth_calibration.map_memory_s` the match's heading is taken back by that difference.
/// (Far-end heading -0.77° with it and -1.17° without, F1 0.855 against 0.339; -0.32° / -1.80° before the
/// turn's freedom was given at the turn's end and to the yaw as well, which also frees the heading hold's
/// small corrections on the straight; crates/daemon/NOTES.md, issue 19 session 18.)
#[test]
fn a_calibration_that_moves_early_does_not_turn_the_heading_in_a_long_corridor() {
    let world = sim::world::World::builtin("long_corridor").unwrap();
    let opts = sim::offline::OfflineOptions {
        seed: 1,
        cfg_text: radarmap::demo::DEMO_RADAR_CFG.to_string(),
        model: turned_board(),
        ..sim::offline::OfflineOptions::default()
    };
    let run = sim::offline::generate(&world, &opts).unwrap();
    let score_opts = sim::score::ScoreOptions::default();
    let map = |memory_s: Option<f64>| {
        let mut config = radarmap::demo::demo_config(&world, Preset::Default, 0.05);
        if let Some(v) = memory_s {
            config.azimuth_calibration.map_memory_s = v;
        }
        let m = eval::map_run_with(&run, config, radarmap::demo::DEMO_RADAR_CFG).unwrap();
        let s = sim::score::score_run(&m.map, &world, &run.truth, Some(&m.estimate), &score_opts).unwrap();
        (far_end_heading_error_deg(&m, &run), s.f1)
    };
    let (kept_deg, kept_f1) = map(None);
    let (none_deg, none_f1) = map(Some(0.0));
    eprintln!(
        "far-end heading error: default {kept_deg:+.2}° (F1 {kept_f1:.3}), without the memory {none_deg:+.2}° \
         (F1 {none_f1:.3})"
    );
    assert!(
        radarmap::demo::demo_config(&world, Preset::Default, 0.05)
            .azimuth_calibration
            .map_memory_s
            > 0.0
    );
    assert!(
        kept_deg.abs() < 0.75 * none_deg.abs(),
        "heading error at the far end {kept_deg:+.2}° with the memory, {none_deg:+.2}° without"
    );
    assert!(
        kept_f1 > none_f1,
        "F1 {kept_f1:.3} with the memory, {none_f1:.3} without"
    );
}

#[test]
fn a_radar_turned_past_the_calibrations_bound_is_said_at_the_end() {
    // 5° turned on its mount (the correction stops at 3.4°): the run's end says so and what to do.
    let world = sim::world::World::builtin("thesis_hallway").unwrap();
    let opts = |bias_deg: f64| sim::offline::OfflineOptions {
        seed: 1,
        cfg_text: radarmap::demo::DEMO_RADAR_CFG.to_string(),
        model: sim::radar::RadarModel {
            azimuth_bias_deg: bias_deg,
            ..sim::radar::RadarModel::default()
        },
        ..sim::offline::OfflineOptions::default()
    };
    let warnings = |bias_deg: f64| {
        let run = sim::offline::generate(&world, &opts(bias_deg)).unwrap();
        let config = radarmap::demo::demo_config(&world, Preset::Default, 0.05);
        eval::map_run_with(&run, config, radarmap::demo::DEMO_RADAR_CFG)
            .unwrap()
            .summary_warnings
    };
    let turned = warnings(5.0);
    assert!(
        turned
            .iter()
            .any(|w| w.contains("held at its bound") && w.contains("measure the mount")),
        "{turned:?}"
    );
    let straight = warnings(0.0);
    assert!(straight.iter().all(|w| !w.contains("bound")), "{straight:?}");
}

/// The metal box (the robot turns in place) mapped from a run generated with `model`, with the default
/// preset changed by `change`.
fn box_scores(
    model: sim::radar::RadarModel,
    change: impl Fn(&mut radarmap::config::Config),
) -> sim::score::Scores {
    world_scores("thesis_box", model, change)
}

/// `world`'s run (seed 1, the shipped radar `.cfg`, `model`) mapped with the default preset at 5 cm, changed
/// by `change`, and scored.
fn world_scores(
    world: &str,
    model: sim::radar::RadarModel,
    change: impl Fn(&mut radarmap::config::Config),
) -> sim::score::Scores {
    let world = sim::world::World::builtin(world).unwrap();
    let opts = sim::offline::OfflineOptions {
        seed: 1,
        cfg_text: radarmap::demo::DEMO_RADAR_CFG.to_string(),
        model,
        ..sim::offline::OfflineOptions::default()
    };
    let run = sim::offline::generate(&world, &opts).unwrap();
    let mut config = radarmap::demo::demo_config(&world, Preset::Default, 0.05);
    change(&mut config);
    let m = eval::map_run_with(&run, config, radarmap::demo::DEMO_RADAR_CFG).unwrap();
    sim::score::score_run(
        &m.map,
        &world,
        &run.truth,
        Some(&m.estimate),
        &sim::score::ScoreOptions::default(),
    )
    .unwrap()
}

/// A board whose detector runs 1 dB hotter than its `.cfg` says makes about 14 CFAR false alarms a frame.
/// Mapped, each clears a ray through the walls; confirmed from frame to frame (`mapping.confirm`), they go.
/// Their Doppler is noise, so most are classed moving: a mover clears the cells around it only when a mover
/// of the frames before lay near it, or the false alarms erase the walls they fall near (F1 0.58, 18 % of
/// the wall cells free, before movers were confirmed).
#[test]
fn false_alarms_of_a_hot_detector_do_not_erase_the_walls() {
    let hot = sim::radar::RadarModel {
        cfar_offset_db: -1.0,
        ..sim::radar::RadarModel::default()
    };
    let on = box_scores(hot.clone(), |_| {});
    let off = box_scores(hot, |c| c.mapping.confirm = ogm::ConfirmConfig::off());
    eprintln!("confirmed {on:?}\nunconfirmed {off:?}");
    assert!(
        on.f1 > off.f1,
        "F1 confirmed {:.3}, unconfirmed {:.3}",
        on.f1,
        off.f1
    );
    assert!(on.f1 >= 0.85, "F1 confirmed {:.3}", on.f1);
    assert!(
        on.free_on_wall_ratio <= 0.05,
        "free on wall confirmed {:.3}",
        on.free_on_wall_ratio
    );
    // (Unconfirmed, the false alarms left ghosts here until the filter's velocity told the walls from the
    // movers; now the unconfirmed map has none either, and what confirmation saves is the walls.)
    assert!(
        on.ghost_ratio == 0.0 || on.ghost_ratio < 0.5 * off.ghost_ratio,
        "ghosts confirmed {:.4}, unconfirmed {:.4}",
        on.ghost_ratio,
        off.ghost_ratio
    );
    assert_below(
        "free on wall, confirmed against unconfirmed",
        on.free_on_wall_ratio,
        off.free_on_wall_ratio,
    );
}

/// On a hot board the frame's velocity fit is now and then wrong (three false alarms for every wall
/// detection, and RANSAC's consensus among them), and it calls that frame's wall detections moving. They lie
/// where the walls were seen the frame before, so they pass the movers' confirmation, and they cleared the
/// wall cells around them. The filter's velocity before the frame says they are static: they are mapped as
/// such and clear nothing, while the false alarms that confirm by chance still clear where they are (and a
/// wall detection whose own Doppler is two bins off, now and then).
#[test]
fn wall_detections_a_wrong_fit_calls_moving_clear_nothing() {
    let world = sim::world::World::builtin("thesis_box").unwrap();
    let opts = sim::offline::OfflineOptions {
        seed: 1,
        cfg_text: radarmap::demo::DEMO_RADAR_CFG.to_string(),
        model: sim::radar::RadarModel {
            cfar_offset_db: -1.0,
            ..sim::radar::RadarModel::default()
        },
        ..sim::offline::OfflineOptions::default()
    };
    let run = sim::offline::generate(&world, &opts).unwrap();
    let config = radarmap::demo::demo_config(&world, Preset::Default, 0.05);
    let loaded = radarmap::demo::loaded_with_cfg(config, "quality", radarmap::demo::DEMO_RADAR_CFG).unwrap();
    let mut core = radarmap::core::Core::new(loaded.core_config()).unwrap();
    let (mut frame, mut walls_cleared, mut others_cleared) = (0usize, 0usize, 0usize);
    for ev in &run.events {
        match ev {
            sim::offline::Event::Radar { stamp_ns, bytes, .. } => {
                let report = core.step(&radarmap::core::CoreInput::Radar {
                    stamp_ns: *stamp_ns,
                    packet: bytes.clone(),
                });
                let truth = run.detections.get(frame).cloned().unwrap_or_default();
                frame += 1;
                let radarmap::core::StepReport::Radar(r) = report else {
                    continue;
                };
                assert_eq!(r.cleared_as_mover.len(), truth.len());
                for (cleared, d) in r.cleared_as_mover.iter().zip(&truth) {
                    match (cleared, d.source) {
                        (true, sim::radar::Source::Surface) => walls_cleared += 1,
                        (true, _) => others_cleared += 1,
                        _ => {}
                    }
                }
            }
            sim::offline::Event::Imu { sample } => {
                core.step(&radarmap::core::CoreInput::Imu(*sample));
            }
        }
    }
    let stats = core.stats();
    eprintln!(
        "wall detections cleared as movers {walls_cleared}, others {others_cleared}; called moving by a wrong \
         fit {}",
        stats.movers_static_to_filter
    );
    // (48 against 342 before the filter's velocity had a say; 8 against 311 with it: a wall detection's
    // Doppler is two bins off now and then on its own)
    assert!(
        walls_cleared * 20 <= others_cleared,
        "{walls_cleared} wall detections cleared as movers, against {others_cleared} others"
    );
    assert!(
        stats.movers_static_to_filter > 0,
        "no fit was overruled: the test does not test"
    );
    assert!(
        others_cleared > 0,
        "no mover cleared at all: the test does not test"
    );
}

/// People who stood and walked on leave no trail: their detections are movers that are there again a frame
/// later, a few centimetres on, so they pass the movers' confirmation and clear the cells around them.
/// Without that clearing the people's trails are ghosts (nominal radar: 5.0 % against 0.3 %), and the clearing
/// takes no wall: recall and free-on-wall stay. (One run's F1 is the pose's as much as the map's: 0.799 with
/// the clearing and 0.836 without, on a different path through the same detections.)
#[test]
fn confirmed_movers_still_clear_the_trails_people_leave() {
    let model = sim::radar::RadarModel::default();
    let on = world_scores("hallway_people", model.clone(), |_| {});
    let off = world_scores("hallway_people", model, |c| {
        c.mapping.radar_model.mover_clear_radius_m = 0.0
    });
    eprintln!("clearing {on:?}\nno clearing {off:?}");
    assert_below(
        "ghosts, clearing against none",
        on.ghost_ratio,
        0.5 * off.ghost_ratio,
    );
    assert_below(
        "recall, none against clearing (less 0.02)",
        off.recall - 0.02,
        on.recall,
    );
    assert_below(
        "free on wall, clearing against none (plus 0.005)",
        on.free_on_wall_ratio,
        off.free_on_wall_ratio + 0.005,
    );
}

/// Asserts `a < b`, printing both with `what`.
fn assert_below(what: &str, a: f64, b: f64) {
    assert!(a < b, "{what}: {a:.3} is not below {b:.3}");
}

/// Issue 19's box target (ghosts <= 5 %): the far plate's mirror image behind the near plate's glint goes
/// from the saved map (`walls.image_ratio`), the plates stay.
#[test]
fn the_box_keeps_its_plates_and_loses_their_mirror_images() {
    let model = sim::radar::RadarModel::default();
    let on = box_scores(model.clone(), |_| {});
    let off = box_scores(model, |c| c.mapping.walls.image_ratio = 0.0);
    eprintln!("image test on {on:?}\noff {off:?}");
    assert!(on.ghost_ratio <= 0.05, "ghosts {:.3}", on.ghost_ratio);
    assert!(
        on.ghost_ratio < off.ghost_ratio,
        "ghosts on {:.3}, off {:.3}",
        on.ghost_ratio,
        off.ghost_ratio
    );
    assert!(
        on.recall >= off.recall - 0.01,
        "recall on {:.3}, off {:.3}",
        on.recall,
        off.recall
    );
}

/// A confirmation gate that does not fit the board drops most detections: that is said, not silent.
#[test]
fn a_confirmation_gate_too_narrow_for_the_board_is_warned_about() {
    let world = sim::world::World::builtin("thesis_hallway").unwrap();
    let run = eval::generate(&world, 1).unwrap();
    let warning = |gate_m: f64, gate_per_m: f64| {
        let mut config = radarmap::demo::demo_config(&world, Preset::Default, 0.05);
        config.mapping.confirm.gate_m = gate_m;
        config.mapping.confirm.gate_per_m = gate_per_m;
        let loaded = radarmap::demo::loaded_with_cfg(config, "test", radarmap::demo::DEMO_RADAR_CFG).unwrap();
        let mut core = radarmap::core::Core::new(loaded.core_config()).unwrap();
        for ev in &run.events {
            match ev {
                sim::offline::Event::Radar { stamp_ns, bytes, .. } => {
                    core.step(&radarmap::core::CoreInput::Radar {
                        stamp_ns: *stamp_ns,
                        packet: bytes.clone(),
                    });
                }
                sim::offline::Event::Imu { sample } => {
                    core.step(&radarmap::core::CoreInput::Imu(*sample));
                }
            }
        }
        (core.confirm_warning(), core.stats())
    };
    let (fitting, s) = warning(0.15, 0.06);
    assert!(fitting.is_none(), "{fitting:?}");
    assert!(
        s.detections_unconfirmed > 0 && s.detections_unconfirmed < s.detections_mapped,
        "{s:?}"
    );
    let (narrow, s) = warning(0.001, 0.0);
    assert!(s.detections_unconfirmed > s.detections_mapped, "{s:?}");
    let w = narrow.expect("a warning");
    assert!(w.contains("mapping.confirm") && w.contains("gate_m"), "{w}");
}

/// `world`'s run (seed 1, the shipped radar `.cfg`, a nominal radar) with an IMU whose heading drifts by
/// `deg_per_min`.
fn drifting_imu_run(world: &sim::world::World, deg_per_min: f64) -> sim::offline::OfflineRun {
    let opts = sim::offline::OfflineOptions {
        seed: 1,
        cfg_text: radarmap::demo::DEMO_RADAR_CFG.to_string(),
        imu_errors: sim::robot::ImuErrors {
            drift_rps: (deg_per_min / 60.0).to_radians(),
            ..sim::robot::ImuErrors::default()
        },
        ..sim::offline::OfflineOptions::default()
    };
    sim::offline::generate(world, &opts).unwrap()
}

/// The long corridor (16 m out and back) with an IMU whose heading drifts by 2°/min and a nominal radar:
/// the walls' directions (`mapping.wall_heading`) measure the heading against the first walls, so the
/// estimate's heading error in the second half of the run is smaller with them than with the scan match
/// alone (which follows the walls it drew with the drifted heading). With the map's memory of the angle
/// calibration (`azimuth_calibration.map_memory_s`, on by default) the nominal radar's first-seconds
/// calibration (-1.9°, its Doppler grid's bands) is held out of the heading and drawn into the walls, and the
/// walls then measure 0.41° against the scan match's 0.40° on this run (0.13° against 0.35° without it;
/// crates/daemon/NOTES.md, issue 19 session 17): the walls' own effect is measured without it (0.38°
/// against 0.54°; 0.13° / 0.35° before the turn's freedom reached the yaw, session 18).
#[test]
fn the_walls_directions_take_out_an_imu_heading_drift() {
    let world = sim::world::World::builtin("long_corridor").unwrap();
    let run = drifting_imu_run(&world, 2.0);
    let end_s = run.truth.last().map_or(0.0, |p| p.t_s);
    let heading_error_deg = |enabled: bool| {
        let mut config = radarmap::demo::demo_config(&world, Preset::Default, 0.05);
        config.azimuth_calibration.map_memory_s = 0.0;
        config.mapping.wall_heading.enabled = enabled;
        let m = eval::map_run_with(&run, config, radarmap::demo::DEMO_RADAR_CFG).unwrap();
        let errors: Vec<f64> = m
            .estimate
            .iter()
            .filter(|e| e.t_s > 0.5 * end_s)
            .filter_map(|e| {
                let t = sim::score::truth_at(&run.truth, e.t_s)?;
                let d = (e.yaw_rad - t.yaw_rad + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU)
                    - std::f64::consts::PI;
                Some(d.to_degrees().abs())
            })
            .collect();
        let mean = errors.iter().sum::<f64>() / errors.len().max(1) as f64;
        (mean, m.stats.wall_heading_fused, m.wall_heading)
    };
    let (on_deg, fused, stats) = heading_error_deg(true);
    let (off_deg, off_fused, _) = heading_error_deg(false);
    eprintln!(
        "mean |heading error| in the second half: on {on_deg:.3}° ({fused} fused, {stats:?}), off {off_deg:.3}°"
    );
    assert_eq!(off_fused, 0);
    assert!(fused >= 20, "only {fused} wall-heading fixes fused: {stats:?}");
    assert!(
        on_deg < 0.8 * off_deg,
        "heading error with the walls' directions {on_deg:.3}° not well under without {off_deg:.3}°"
    );
}

/// `eval::map_run_from_truth` maps every frame from the true pose (what the developer tools use to tell the
/// mapper's errors from the pose's): with an IMU that drifts 3°/min, the map drawn from the estimate loses F1
/// that the same detections placed by the true pose keep.
#[test]
fn the_true_pose_map_separates_the_mappers_errors_from_the_poses() {
    let world = sim::world::World::builtin("l_corridor").unwrap();
    let run = drifting_imu_run(&world, 3.0);
    let config = || radarmap::demo::demo_config(&world, Preset::Default, 0.05);
    let score = |m: &eval::MapRun| {
        sim::score::score_run(&m.map, &world, &run.truth, Some(&m.estimate), &Default::default()).unwrap()
    };
    let estimated = eval::map_run_with(&run, config(), radarmap::demo::DEMO_RADAR_CFG).unwrap();
    let from_truth = eval::map_run_from_truth(&run, config(), radarmap::demo::DEMO_RADAR_CFG).unwrap();
    let (e, t) = (score(&estimated), score(&from_truth));
    eprintln!(
        "F1 from the estimate {:.3} (ATE {:.3} m), from the true pose {:.3}",
        e.f1,
        e.ate_rmse_m.unwrap_or(0.0),
        t.f1
    );
    assert_eq!(estimated.radar_frames, from_truth.radar_frames);
    assert!(t.f1 > 0.9, "the true pose's map scores {:.3}", t.f1);
    assert!(
        t.f1 > e.f1 + 0.02,
        "true pose {:.3} not above the estimate's {:.3}",
        t.f1,
        e.f1
    );
}

/// `radarmap eval --from-true-pose`: every map of the report is the one `eval::map_run_from_truth` draws from
/// the same generated run (bit for bit), and the table says the pose was the truth.
#[test]
fn eval_from_the_true_pose_maps_what_map_run_from_truth_maps() {
    let dir = tempfile::tempdir().unwrap();
    let report = eval::run(&eval::EvalOptions {
        worlds: vec!["l_corridor".into()],
        presets: vec![Preset::Default],
        resolutions_m: vec![0.1],
        seeds: 1,
        from_true_pose: true,
        ..eval::EvalOptions::new(dir.path())
    })
    .unwrap();
    assert!(report.from_true_pose);
    let world = sim::world::World::builtin("l_corridor").unwrap();
    let run = eval::generate(&world, 1).unwrap();
    let config = || radarmap::demo::demo_config(&world, Preset::Default, 0.1);
    let score = |m: &eval::MapRun| {
        sim::score::score_run(&m.map, &world, &run.truth, Some(&m.estimate), &Default::default()).unwrap()
    };
    let truth = score(&eval::map_run_from_truth(&run, config(), radarmap::demo::DEMO_RADAR_CFG).unwrap());
    let estimate = score(&eval::map_run_with(&run, config(), radarmap::demo::DEMO_RADAR_CFG).unwrap());
    eprintln!(
        "from the true pose {:.4}, from the estimate {:.4}, the report {:.4}",
        truth.f1, estimate.f1, report.rows[0].f1
    );
    assert_eq!(report.rows[0].f1, truth.f1);
    assert_ne!(report.rows[0].f1, estimate.f1, "the option changed nothing");
    let md = std::fs::read_to_string(dir.path().join("eval.md")).unwrap();
    assert!(md.starts_with("Every map was drawn from the true pose"), "{md}");
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("eval.json")).unwrap()).unwrap();
    assert_eq!(json["from_true_pose"], true);
}

/// A real capture (`dynmer1`: a static AWR1843, SDK 3.6, a person walking in front of it): the radar does not
/// turn, so whatever straight structure its static detections show, the walls' directions must not read a
/// heading change from it. (Its 13 windows show none: no direction reaches even 1.2 times the median
/// sharpness, so this holds the rule's silence on a real board, not its accuracy.) Its static detections (|Doppler| within 1.5 bins, 5 m) are fed in the sensor frame,
/// as a robot standing still would map them.
#[test]
fn a_static_real_radar_reads_no_heading_change_from_its_walls() {
    let Some(dir) = radarmap_tests::shared_dir("fixtures/awr1843") else {
        return;
    };
    let bytes = std::fs::read(dir.join("dynmer1.dat")).unwrap();
    let cfg_text = std::fs::read_to_string(dir.join("dynmer1.cfg")).unwrap();
    let params = awr1843::cfg::parse(&cfg_text).unwrap().params().unwrap();
    let max_doppler_mps = 1.5 * params.velocity_resolution_mps;
    let mut frames: Vec<Vec<([f64; 2], f64)>> = Vec::new();
    let mut decoder = awr1843::FrameDecoder::new(awr1843::DecoderConfig::default());
    decoder.decode_all(&bytes, |f| {
        if let Ok(f) = f {
            frames.push(
                f.detections()
                    .filter(|d| f64::from(d.doppler_mps).abs() <= max_doppler_mps)
                    .map(|d| {
                        // TI sensor frame (y forward, x right) to the map's (x forward, y left)
                        let (x, y) = (f64::from(d.y_m), -f64::from(d.x_m));
                        ([x, y], x.hypot(y))
                    })
                    .collect(),
            );
        }
    });
    assert!(frames.len() >= 190, "{} frames", frames.len());
    let mut h = ogm::WallHeading::new(ogm::WallHeadingConfig {
        settle_s: 3.0,
        ..ogm::WallHeadingConfig::default()
    })
    .unwrap();
    // 100 ms frames (dynmer1.cfg)
    let fixes: Vec<ogm::HeadingFix> = frames
        .iter()
        .enumerate()
        .filter_map(|(k, f)| h.observe(k as u64 * 100_000_000, f, 0.0))
        .collect();
    let corrections: Vec<f64> = fixes.iter().map(|f| f.correction_rad.to_degrees()).collect();
    eprintln!(
        "dynmer1: {:?}, anchors {:?}, corrections {corrections:.3?} deg",
        h.stats(),
        h.anchors_rad()
    );
    assert!(h.stats().windows >= 10, "{:?}", h.stats());
    for f in &fixes {
        assert!(
            f.correction_rad.abs() < 0.3f64.to_radians(),
            "a static radar read a heading change of {:.3}°: {f:?}",
            f.correction_rad.to_degrees()
        );
    }
}

//! Issue 18 (short offline runs: the first 200 frames of thesis_hallway, 150 of thesis_box): the firmware's variants of the shipped `.cfg` (3 TX with elevation, a range bias,
//! extendedMaxVelocity) map a simulated world with no frame rejected, a `.cfg` that is not the board's gets
//! every frame rejected with a WARN naming the reason, and the empty map is still written as valid files.

use radarmap::config::Preset;
use radarmap::core::{Core, CoreInput, RejectReason, StepReport};
use radarmap::demo::{DEMO_RADAR_CFG, demo_config, loaded_with_cfg};
use radarmap::eval;

const RADAR_3TX_CFG: &str = include_str!("../config/radar_3tx.cfg");

fn set_line(text: &str, command: &str, line: &str) -> String {
    awr1843::cfg::replace_command(text, command, line).expect("the shipped .cfg has the command")
}

fn range_bias_cfg() -> String {
    set_line(
        DEMO_RADAR_CFG,
        "compRangeBiasAndRxChanPhase",
        "compRangeBiasAndRxChanPhase 0.05 1 0 1 0 1 0 1 0 1 0 1 0 1 0 1 0 1 0 1 0 1 0 1 0",
    )
}

fn extended_cfg() -> String {
    set_line(DEMO_RADAR_CFG, "extendedMaxVelocity", "extendedMaxVelocity -1 1")
}

/// The first `frames` radar frames of an offline run of `world` with `cfg` (and the IMU samples between).
fn short_run(world: &sim::world::World, cfg: &str, frames: usize) -> sim::offline::OfflineRun {
    let mut run = eval::generate_with_cfg(world, 1, cfg).unwrap();
    let mut radar = 0;
    let cut = run
        .events
        .iter()
        .position(|e| {
            if matches!(e, sim::offline::Event::Radar { .. }) {
                radar += 1;
            }
            radar > frames
        })
        .unwrap_or(run.events.len());
    run.events.truncate(cut);
    run
}

#[test]
fn every_variant_of_the_shipped_cfg_maps_the_world_with_no_frame_rejected() {
    let world = sim::world::World::builtin("thesis_hallway").unwrap();
    let opts = sim::score::ScoreOptions::default();
    let variants = [
        ("radar.cfg", DEMO_RADAR_CFG.to_string()),
        ("radar_3tx.cfg", RADAR_3TX_CFG.to_string()),
        ("range bias 0.05 m", range_bias_cfg()),
        ("extendedMaxVelocity", extended_cfg()),
    ];
    let mut f1 = Vec::new();
    for (name, cfg) in &variants {
        let run = short_run(&world, cfg, 200);
        let elevated = run.detections.iter().flatten().filter(|d| d.z_m != 0.0).count();
        assert_eq!(
            elevated > 0,
            *name == "radar_3tx.cfg",
            "{name}: {elevated} points with z"
        );
        let m = eval::map_run_cfg(&world, &run, Preset::Default, 0.05, cfg).unwrap();
        assert!(m.radar_frames >= 200, "{name}: {} frames", m.radar_frames);
        assert_eq!(m.stats.radar_rejected, 0, "{name}: frames rejected");
        // Scored over what the robot drove in those frames.
        let truth_end = run
            .events
            .iter()
            .rev()
            .find_map(|e| match e {
                sim::offline::Event::Radar { stamp_ns, .. } => Some(*stamp_ns as f64 / 1e9),
                _ => None,
            })
            .unwrap_or(0.0);
        let truth: Vec<_> = run.truth.iter().filter(|p| p.t_s <= truth_end).cloned().collect();
        let score = sim::score::score_run(&m.map, &world, &truth, Some(&m.estimate), &opts).unwrap();
        eprintln!("{name}: F1 {:.3}", score.f1);
        assert!(score.f1 > 0.3, "{name}: F1 {:.3}", score.f1);
        f1.push(score.f1);
    }
    // The variants see the same world: their maps score alike (the full runs are in crates/daemon/NOTES.md).
    for (i, (name, _)) in variants.iter().enumerate().skip(1) {
        assert!(
            f1[i] > f1[0] - 0.05,
            "{name}: F1 {:.3} against {:.3} with radar.cfg",
            f1[i],
            f1[0]
        );
    }
}

#[test]
fn a_log_whose_frames_are_all_rejected_warns_with_the_reason_and_writes_a_valid_empty_map() {
    let world = sim::world::World::builtin("thesis_box").unwrap();
    // The board runs a range bias; the daemon is given the shipped .cfg without it.
    let run = short_run(&world, &range_bias_cfg(), 150);
    let loaded = loaded_with_cfg(demo_config(&world, Preset::Default, 0.05), "test", DEMO_RADAR_CFG).unwrap();
    let mut core = Core::new(loaded.core_config()).unwrap();
    let (mut radar, mut rejected) = (0u64, 0u64);
    for ev in &run.events {
        match ev {
            sim::offline::Event::Radar { stamp_ns, bytes, .. } => {
                radar += 1;
                let rep = core.step(&CoreInput::Radar {
                    stamp_ns: *stamp_ns,
                    packet: bytes.clone(),
                });
                if let StepReport::RadarRejected { reason, .. } = rep {
                    assert!(reason.contains("range"), "{reason}");
                    rejected += 1;
                }
            }
            sim::offline::Event::Imu { sample } => {
                core.step(&CoreInput::Imu(*sample));
            }
        }
    }
    core.finish();
    let s = core.stats();
    assert!(rejected * 10 >= radar * 9, "{rejected} of {radar} rejected");
    assert_eq!(s.radar_rejected, rejected);
    let range = RejectReason::Integrity(awr1843::IntegrityCheck::Range);
    assert_eq!(s.rejected_by.get(range), rejected, "{}", s.rejected_by.summary());
    assert!(
        s.rejected_by.summary().starts_with("range "),
        "{}",
        s.rejected_by.summary()
    );
    // 150 frames at 15 Hz: two 5 s windows, each over 10 % rejected.
    let warnings = core.reject_warnings();
    assert_eq!(warnings.len(), 2, "{warnings:?}");
    let text = warnings[0].to_string();
    assert_eq!(warnings[0].reason, range);
    assert!(text.contains("range bias"), "{text}");
    assert!(text.contains("bins"), "the offending value: {text}");
    // The STATUS line says who rejected what.
    let d = radarmap::record::Diagnostics {
        core_frames_rejected: s.rejected_by.total(),
        core_rejected_by: s
            .rejected_by
            .nonzero()
            .into_iter()
            .map(|(n, c)| (n.to_string(), c))
            .collect(),
        ..Default::default()
    };
    let line = radarmap::live::health::status_line(&d);
    assert!(
        line.contains(&format!("{rejected} frames rejected (range {rejected})")),
        "{line}"
    );
    // An empty map is still a map: PGM, YAML and PNG, all unknown.
    let map = core.map_array();
    assert_eq!((map.width, map.height), (0, 0), "nothing was mapped");
    let dir = tempfile::tempdir().unwrap();
    let files = radarmap::record::write_map_files(&map, &dir.path().join("map.pgm")).unwrap();
    let (_, loaded_map) = ogm::load_map(&dir.path().join("map.yaml")).unwrap();
    assert_eq!((loaded_map.width, loaded_map.height), (1, 1));
    assert_eq!(loaded_map.data, vec![-1]);
    let decoder = png::Decoder::new(std::io::BufReader::new(std::fs::File::open(&files[2]).unwrap()));
    let reader = decoder.read_info().unwrap();
    assert_eq!((reader.info().width, reader.info().height), (1, 1));
    let (w, h, pixels) = ogm::parse_pgm(&std::fs::read(&files[0]).unwrap()).unwrap();
    assert_eq!((w, h, pixels), (1, 1, vec![205]), "one unknown cell");
    // `run --save-map` and `demo` write through demo::write_map.
    let pgm = radarmap::demo::write_map(&map, &dir.path().join("run_map")).unwrap();
    assert!(ogm::parse_pgm(&std::fs::read(pgm).unwrap()).is_ok());
}

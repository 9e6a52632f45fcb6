//! Every real `.cfg` in `../shared/fixtures` parses, and its derived parameters match what the TI
//! visualizer printed in the file's header comment.

use std::path::Path;

use awr1843::cfg;

/// Reads `% Key:value` from the visualizer's comment block.
fn header_value(text: &str, key: &str) -> Option<f64> {
    text.lines().find_map(|l| {
        l.strip_prefix('%')?
            .trim()
            .strip_prefix(key)?
            .strip_prefix(':')?
            .trim()
            .parse()
            .ok()
    })
}

#[test]
fn every_shared_cfg_parses_and_matches_its_visualizer_header() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/fixtures");
    if !root.is_dir() {
        println!("SKIPPED: ../shared not found");
        return;
    }
    let mut checked = 0;
    for dir in ["thesis", "awr1843"] {
        for entry in std::fs::read_dir(root.join(dir)).unwrap() {
            let path = entry.unwrap().path();
            if path.extension().and_then(|e| e.to_str()) != Some("cfg") {
                continue;
            }
            let text = std::fs::read_to_string(&path).unwrap();
            let config = cfg::parse(&text).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
            let p = config
                .params()
                .unwrap_or_else(|e| panic!("{}: {e}", path.display()));
            if let Some(r) = header_value(&text, "Range Resolution(m)") {
                assert!(
                    (p.range_resolution_m - r).abs() < 0.0015,
                    "{}: {} vs {r}",
                    path.display(),
                    p.range_resolution_m
                );
            }
            if let Some(d) = header_value(&text, "Frame Duration(msec)") {
                assert!((p.frame_period_s * 1e3 - d).abs() < 1e-6, "{}", path.display());
            }
            if let Some(a) = header_value(&text, "Azimuth Resolution(deg)") {
                assert!(
                    (p.azimuth_resolution_rad.to_degrees() - a).abs() < 0.6,
                    "{}",
                    path.display()
                );
            }
            checked += 1;
        }
    }
    assert_eq!(checked, 6, "2 thesis + 4 awr1843 cfg files");
}

#[test]
fn thesis_cfg_derives_two_tx_512_bins_and_static_clutter_removal_line() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/fixtures/thesis/1843_3d.cfg");
    let Ok(text) = std::fs::read_to_string(&root) else {
        println!("SKIPPED: ../shared not found");
        return;
    };
    let c = cfg::parse(&text).unwrap();
    assert_eq!(c.lines.len(), 23);
    assert!(c.commands().any(|c| *c
        == cfg::Command::ClutterRemoval {
            subframe_idx: -1,
            enabled: 1
        }));
    let p = c.params().unwrap();
    assert_eq!(
        (p.num_tx, p.num_rx, p.num_range_bins, p.num_doppler_bins),
        (2, 4, 512, 32)
    );
    assert!((p.max_range_m - 16.0).abs() < 0.05);
    assert_eq!(p.detected_objects_mode, Some(1));
}

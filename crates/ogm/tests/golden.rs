//! OctoMap-compatible mode against OctoMap's own maps (`../shared/bench/octobench/golden/`): the PGM is
//! pixel-identical (same size, same origin) and the known-cell count and log-odds sum match
//! `octomap_reference.json`.
//!
//! `hallway` runs in the normal suite. `long` (8.8 MB, regenerated with `gen_scans.py`, about 15 s of
//! Python, then 117 M cell updates at 2 cm) is release-only:
//! `cargo test -p ogm --release --test golden -- --ignored`.

use std::io::Read;
use std::path::{Path, PathBuf};

use ogm::scanlog::ScanLog;
use ogm::{CellValues, GridConfig, InsertStats, MapSaverFlavor, OccupancyGrid};

fn bench_dir() -> Option<PathBuf> {
    let d = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/bench/octobench");
    if d.is_dir() {
        Some(d)
    } else {
        println!("SKIPPED: ../shared not found");
        None
    }
}

/// Golden PGM: (width, height, origin "x y" as printed, pixels).
fn read_golden(path: &Path) -> (u32, u32, String, Vec<u8>) {
    let mut bytes = Vec::new();
    flate2::read::GzDecoder::new(std::fs::File::open(path).unwrap())
        .read_to_end(&mut bytes)
        .unwrap();
    let text = String::from_utf8_lossy(&bytes[..200.min(bytes.len())]).into_owned();
    let comment = text.lines().nth(1).unwrap();
    let origin = comment.split(" origin ").nth(1).unwrap().to_string();
    let (w, h, pix) = ogm::parse_pgm(&bytes).unwrap();
    (w, h, origin, pix)
}

/// The grid after inserting the whole log: scan by scan (`threads` = 1) or with
/// `insert_scans_octomap` and a walker thread.
fn build(log: &ScanLog, res: f64, maxrange: f64, threads: usize) -> (OccupancyGrid, Vec<InsertStats>) {
    let mut grid = OccupancyGrid::new(GridConfig::with_resolution(res)).unwrap();
    let stats = if threads == 1 {
        log.scans
            .iter()
            .map(|s| grid.insert_scan_octomap([s.x_m as f32, s.y_m as f32], &s.world_xy, Some(maxrange)))
            .collect()
    } else {
        let scans = log.octomap_scans();
        grid.insert_scans_octomap(&scans, Some(maxrange), threads)
    };
    (grid, stats)
}

/// Every known cell with its log-odds bits, in the grid's fixed order.
fn cell_bits(g: &OccupancyGrid) -> Vec<(i32, i32, u32)> {
    g.known_cells()
        .map(|c| (c.kx, c.ky, c.logodds.to_bits()))
        .collect()
}

fn check(dir: &Path, log_name: &str, log: &ScanLog, res: f64, maxrange: f64, threads: usize) {
    let key = format!("{log_name}_{res:.2}_{maxrange:.1} threads {threads}");
    let reference: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("golden/octomap_reference.json")).unwrap())
            .unwrap();
    let r = &reference[&format!("{log_name}_{res:.2}_{maxrange:.1}")];
    let (grid, stats) = build(log, res, maxrange, threads);
    assert!(stats.iter().all(|st| st.points_rejected == 0));
    assert_eq!(
        log.scans.len() as u64,
        r["scans"].as_u64().unwrap(),
        "{key}: scans"
    );
    assert_eq!(
        log.points() as u64,
        r["points"].as_u64().unwrap(),
        "{key}: points"
    );
    assert_eq!(
        grid.known_cell_count() as u64,
        r["leafs"].as_u64().unwrap(),
        "{key}: known cells vs leafs"
    );
    let lo_sum = grid.logodds_sum();
    let want = r["lo_sum"].as_f64().unwrap();
    assert!((lo_sum - want).abs() < 2e-3, "{key}: lo_sum {lo_sum} vs {want}");

    let map = grid.to_occupancy_array(CellValues::Trinary);
    let pix = ogm::map_saver_pixels(&map, MapSaverFlavor::Ros1);
    let (w, h, origin, golden) =
        read_golden(&dir.join(format!("golden/octomap_{log_name}_{res:.2}_{maxrange:.1}.pgm.gz")));
    assert_eq!((map.width, map.height), (w, h), "{key}: size");
    assert_eq!(
        format!("{:.4} {:.4}", map.origin_x_m, map.origin_y_m),
        origin,
        "{key}: origin"
    );
    let differ = pix.iter().zip(&golden).filter(|(a, b)| a != b).count();
    assert_eq!(differ, 0, "{key}: {differ} pixels differ");
    assert_eq!(
        pix.iter().filter(|&&p| p == 0).count() as u64,
        r["pix_occ"].as_u64().unwrap(),
        "{key}: pix_occ"
    );
    assert_eq!(
        pix.iter().filter(|&&p| p == 254).count() as u64,
        r["pix_free"].as_u64().unwrap(),
        "{key}: pix_free"
    );
}

#[test]
fn hallway_matches_octomap() {
    let Some(dir) = bench_dir() else { return };
    let log = ScanLog::parse(&std::fs::read_to_string(dir.join("logs/hallway.txt")).unwrap()).unwrap();
    for (res, maxrange) in [(0.05, 1.0), (0.05, 16.0), (0.02, 16.0)] {
        check(&dir, "hallway", &log, res, maxrange, 1);
        check(&dir, "hallway", &log, res, maxrange, 2);
    }
}

/// The two-thread batch insertion gives the serial path's grid bit for bit (every known cell's log-odds)
/// and the same per-scan statistics.
#[test]
fn hallway_parallel_is_bit_identical_to_serial() {
    let Some(dir) = bench_dir() else { return };
    let log = ScanLog::parse(&std::fs::read_to_string(dir.join("logs/hallway.txt")).unwrap()).unwrap();
    for (res, maxrange) in [(0.05, 1.0), (0.02, 16.0)] {
        let (g1, s1) = build(&log, res, maxrange, 1);
        for threads in [2, 3] {
            let (g2, s2) = build(&log, res, maxrange, threads);
            assert_eq!(s1, s2, "{res} {maxrange}: statistics, {threads} threads");
            assert_eq!(
                cell_bits(&g1),
                cell_bits(&g2),
                "{res} {maxrange}: cells, {threads} threads"
            );
            assert_eq!(g1.tile_count(), g2.tile_count());
        }
    }
}

#[test]
#[ignore = "release-only: regenerates long.txt with python3 (~15 s) and inserts 117 M cell updates; run with \
            `cargo test -p ogm --release --test golden -- --ignored`"]
fn long_matches_octomap() {
    let Some(dir) = bench_dir() else { return };
    let ok = std::process::Command::new("python3")
        .arg("--version")
        .output()
        .is_ok_and(|o| o.status.success());
    if !ok {
        println!("SKIPPED: python3 not found, cannot regenerate long.txt");
        return;
    }
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("long.txt");
    let st = std::process::Command::new("python3")
        .arg(dir.join("gen_scans.py"))
        .arg("long")
        .arg(&out)
        .status()
        .unwrap();
    assert!(st.success(), "gen_scans.py failed");
    let log = ScanLog::parse(&std::fs::read_to_string(&out).unwrap()).unwrap();
    for (res, maxrange) in [(0.05, 1.0), (0.05, 16.0), (0.02, 16.0)] {
        check(&dir, "long", &log, res, maxrange, 1);
        check(&dir, "long", &log, res, maxrange, 2);
    }
}

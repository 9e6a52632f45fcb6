//! Round trips: maps radarmap writes load back with map_server's loader semantics.

use ogm::{
    CellValues, GridConfig, MapSaverFlavor, OccupancyArray, OccupancyGrid, Pose2, RadarHit, RadarModelConfig,
};

fn sample_grid() -> OccupancyGrid {
    let mut g = OccupancyGrid::new(GridConfig::with_resolution(0.05)).unwrap();
    let pts: Vec<[f32; 2]> = (0..40)
        .map(|i| {
            let a = -1.0 + i as f32 * 0.05;
            [3.0 * a.cos() - 0.7, 3.0 * a.sin() + 1.3]
        })
        .collect();
    for k in 0..5 {
        g.insert_scan_octomap([-0.7 + k as f32 * 0.1, 1.3], &pts, Some(2.5));
    }
    let model = RadarModelConfig::default();
    let hits: Vec<RadarHit> = (0..10)
        .map(|i| RadarHit {
            range_m: 2.0,
            azimuth_rad: -0.5 + i as f32 * 0.1,
            snr_db: 25.0,
        })
        .collect();
    for _ in 0..3 {
        g.insert_radar_scan(
            Pose2 {
                x_m: -0.7,
                y_m: 1.3,
                yaw_rad: 2.0,
            },
            &hits,
            &model,
        );
    }
    g
}

fn assert_same_geometry(a: &OccupancyArray, b: &OccupancyArray, origin_tol: f64) {
    assert_eq!((a.width, a.height), (b.width, b.height));
    assert!((a.resolution_m - b.resolution_m).abs() < 1e-6);
    assert!(
        (a.origin_x_m - b.origin_x_m).abs() <= origin_tol,
        "{} {}",
        a.origin_x_m,
        b.origin_x_m
    );
    assert!(
        (a.origin_y_m - b.origin_y_m).abs() <= origin_tol,
        "{} {}",
        a.origin_y_m,
        b.origin_y_m
    );
}

#[test]
fn ros1_trinary_round_trip_is_exact() {
    let g = sample_grid();
    let map = g.to_occupancy_array(CellValues::Trinary);
    assert!(map.data.contains(&100) && map.data.contains(&0) && map.data.contains(&-1));
    let dir = tempfile::tempdir().unwrap();
    let files = ogm::save_map(&map, &dir.path().join("map"), MapSaverFlavor::Ros1).unwrap();
    let yaml = std::fs::read_to_string(&files.yaml).unwrap();
    assert!(
        yaml.starts_with("image: map.pgm\nresolution: 0.050000\norigin: ["),
        "{yaml}"
    );
    let (meta, loaded) = ogm::load_map(&files.yaml).unwrap();
    assert!(!meta.negate);
    assert_eq!(meta.free_thresh, 0.196);
    assert_same_geometry(&map, &loaded, 1e-6);
    assert!(map.data == loaded.data, "round trip differs");
    // Row 0 of the array is min y: the first PGM row is the last array row.
    let pgm = std::fs::read(&files.image).unwrap();
    let (w, _, pix) = ogm::parse_pgm(&pgm).unwrap();
    let top = &map.data[(map.height as usize - 1) * w as usize..];
    let expect: Vec<u8> = top
        .iter()
        .map(|&d| match d {
            100 => 0,
            0 => 254,
            _ => 205,
        })
        .collect();
    assert_eq!(&pix[..w as usize], &expect[..]);
}

#[test]
fn probability_values_load_back_thresholded() {
    let g = sample_grid();
    let map = g.to_occupancy_array(CellValues::Probability);
    let dir = tempfile::tempdir().unwrap();
    let files = ogm::save_map(&map, &dir.path().join("p"), MapSaverFlavor::Ros1).unwrap();
    let (_, loaded) = ogm::load_map(&files.yaml).unwrap();
    for (d, l) in map.data.iter().zip(&loaded.data) {
        let want = if (0..=25).contains(d) {
            0
        } else if *d >= 65 {
            100
        } else {
            -1
        };
        assert_eq!(*l, want, "value {d}");
    }
}

#[test]
fn nav2_round_trip() {
    let g = sample_grid();
    let map = g.to_occupancy_array(CellValues::Trinary);
    let dir = tempfile::tempdir().unwrap();
    let files = ogm::save_map(&map, &dir.path().join("n"), MapSaverFlavor::nav2_default()).unwrap();
    let (meta, loaded) = ogm::load_map(&files.yaml).unwrap();
    assert_eq!(meta.mode, ogm::LoadMode::Trinary);
    assert_eq!(meta.free_thresh, 0.25);
    // nav2 writes the origin at 3 significant digits.
    assert_same_geometry(&map, &loaded, 0.01);
    // With nav2's default free_thresh 0.25, map_server's rule reads unknown (205, occ = 0.196) back as free:
    // a property of those thresholds, not of the files.
    let want: Vec<i8> = map.data.iter().map(|&d| if d < 0 { 0 } else { d }).collect();
    assert!(want == loaded.data, "nav2 round trip differs");
    assert!(
        ogm::save_map(
            &map,
            &dir.path().join("bad"),
            MapSaverFlavor::Nav2 {
                occupied_thresh: 0.2,
                free_thresh: 0.3
            }
        )
        .is_err()
    );
}

#[test]
fn png_round_trip_through_map_server_loader() {
    let g = sample_grid();
    let map = g.to_occupancy_array(CellValues::Trinary);
    let dir = tempfile::tempdir().unwrap();
    ogm::save_png(&map, &dir.path().join("m.png"), 1).unwrap();
    let yaml = ogm::map_saver_yaml(&map, "m.png", MapSaverFlavor::Ros1);
    std::fs::write(dir.path().join("m.yaml"), yaml).unwrap();
    let (_, loaded) = ogm::load_map(&dir.path().join("m.yaml")).unwrap();
    assert_same_geometry(&map, &loaded, 1e-6);
    assert!(map.data == loaded.data, "round trip differs");
    // scaled PNG for people: 3x the size
    let png = ogm::map_png(&map, 3).unwrap();
    let dec = png::Decoder::new(std::io::Cursor::new(png)).read_info().unwrap();
    assert_eq!(dec.info().width, map.width * 3);
}

#[test]
fn loader_errors_are_clear() {
    let dir = tempfile::tempdir().unwrap();
    let y = dir.path().join("x.yaml");
    std::fs::write(&y, "image: missing.pgm\nresolution: 0.05\norigin: [0, 0, 0]\nnegate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\n").unwrap();
    let e = ogm::load_map(&y).unwrap_err();
    assert!(e.to_string().contains("missing.pgm"), "{e}");
    std::fs::write(dir.path().join("bad.pgm"), b"P5\n10 10\n255\n\x00\x01").unwrap();
    std::fs::write(&y, "image: bad.pgm\nresolution: 0.05\norigin: [0, 0, 0]\nnegate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\n").unwrap();
    let e = ogm::load_map(&y).unwrap_err();
    assert!(matches!(e, ogm::LoadError::Image { .. }), "{e}");
    assert!(e.to_string().contains("truncated"), "{e}");
}

#[test]
fn empty_grid_exports_empty_array() {
    let g = OccupancyGrid::new(GridConfig::default()).unwrap();
    let map = g.to_occupancy_array(CellValues::Trinary);
    assert_eq!((map.width, map.height, map.data.len()), (0, 0, 0));
    assert_eq!(
        ogm::map_saver_pgm(&map, MapSaverFlavor::Ros1),
        b"P5\n# CREATOR: map_saver.cpp 0.050 m/pix\n0 0\n255\n"
    );
}

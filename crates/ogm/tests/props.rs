//! Property tests: inserting arbitrary scans never panics and keeps every log-odds value inside the clamps.

use ogm::{GridConfig, OccupancyGrid, OctomapScan, Pose2, RadarHit, RadarModelConfig};
use proptest::prelude::*;

fn coord() -> impl Strategy<Value = f32> {
    prop_oneof![
        20 => -6.0f32..6.0,
        1 => Just(f32::NAN),
        1 => Just(f32::INFINITY),
        1 => Just(1e7f32),
    ]
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 48, ..ProptestConfig::default() })]

    #[test]
    fn octomap_insert_keeps_clamps(
        res_i in 0usize..3,
        scans in prop::collection::vec(((-3.0f32..3.0, -3.0f32..3.0), prop::collection::vec((coord(), coord()), 0..24),
                                        prop_oneof![Just(None), (0.0f64..8.0).prop_map(Some), Just(Some(-1.0))]), 1..8),
    ) {
        let res = [0.05, 0.1, 0.2][res_i];
        let mut g = OccupancyGrid::new(GridConfig::with_resolution(res)).unwrap();
        let p = g.params();
        for ((ox, oy), pts, mr) in &scans {
            let pts: Vec<[f32; 2]> = pts.iter().map(|&(x, y)| [x, y]).collect();
            let st = g.insert_scan_octomap([*ox, *oy], &pts, *mr);
            prop_assert_eq!(st.points_used + st.points_rejected, pts.len());
        }
        for c in g.known_cells() {
            prop_assert!(c.logodds >= p.clamp_min && c.logodds <= p.clamp_max, "{:?}", c);
        }
        prop_assert_eq!(g.known_cells().count(), g.known_cell_count());
    }

    /// The batch insertion with a walker thread equals the serial path bit for bit, statistics included,
    /// on random scans (bad points and origins, every max-range kind, several batches).
    #[test]
    fn parallel_insert_equals_serial(
        res_i in 0usize..3,
        scans in prop::collection::vec(((prop_oneof![30 => -3.0f32..3.0, 1 => Just(f32::NAN)], -3.0f32..3.0),
                                        prop::collection::vec((coord(), coord()), 0..40)), 1..40),
        mr in prop_oneof![Just(None), (0.0f64..8.0).prop_map(Some), Just(Some(-1.0))],
    ) {
        let res = [0.02, 0.05, 0.1][res_i];
        let pts: Vec<Vec<[f32; 2]>> = scans.iter().map(|(_, p)| p.iter().map(|&(x, y)| [x, y]).collect()).collect();
        let batch: Vec<OctomapScan<'_>> = scans
            .iter()
            .zip(&pts)
            .map(|((o, _), p)| OctomapScan { origin_xy: [o.0, o.1], points_xy: p })
            .collect();
        let mut serial = OccupancyGrid::new(GridConfig::with_resolution(res)).unwrap();
        let s1: Vec<_> = batch.iter().map(|s| serial.insert_scan_octomap(s.origin_xy, s.points_xy, mr)).collect();
        let mut par = OccupancyGrid::new(GridConfig::with_resolution(res)).unwrap();
        let s2 = par.insert_scans_octomap(&batch, mr, 2);
        prop_assert_eq!(s1, s2);
        let bits = |g: &OccupancyGrid| g.known_cells().map(|c| (c.kx, c.ky, c.logodds.to_bits())).collect::<Vec<_>>();
        prop_assert_eq!(bits(&serial), bits(&par));
    }

    #[test]
    fn radar_insert_keeps_clamps(
        res_i in 0usize..3,
        scans in prop::collection::vec(((-3.0f64..3.0, -3.0f64..3.0, -4.0f64..4.0),
            prop::collection::vec((prop_oneof![10 => 0.0f32..12.0, 1 => Just(f32::NAN), 1 => Just(-1.0f32)],
                                   -1.0f32..1.0, prop_oneof![10 => 0.0f32..40.0, 1 => Just(f32::NEG_INFINITY)]), 0..16)), 1..6),
    ) {
        let res = [0.05, 0.1, 0.2][res_i];
        let mut g = OccupancyGrid::new(GridConfig::with_resolution(res)).unwrap();
        let p = g.params();
        let model = RadarModelConfig::default();
        for ((x, y, yaw), hits) in &scans {
            let hits: Vec<RadarHit> = hits.iter().map(|&(range_m, azimuth_rad, snr_db)| RadarHit { range_m, azimuth_rad, snr_db }).collect();
            g.insert_radar_scan(Pose2 { x_m: *x, y_m: *y, yaw_rad: *yaw }, &hits, &model);
        }
        for c in g.known_cells() {
            prop_assert!(c.logodds >= p.clamp_min && c.logodds <= p.clamp_max, "{:?}", c);
        }
    }
}

#[test]
fn same_input_same_bits() {
    let run = || {
        let mut g = OccupancyGrid::new(GridConfig::with_resolution(0.02)).unwrap();
        let model = RadarModelConfig::default();
        for k in 0..30 {
            let hits: Vec<RadarHit> = (0..16)
                .map(|i| RadarHit {
                    range_m: 1.0 + (i * 7 % 5) as f32 * 0.6,
                    azimuth_rad: -0.8 + i as f32 * 0.1,
                    snr_db: 12.0 + i as f32,
                })
                .collect();
            g.insert_radar_scan(
                Pose2 {
                    x_m: k as f64 * 0.05,
                    y_m: 0.0,
                    yaw_rad: 0.1,
                },
                &hits,
                &model,
            );
        }
        g.known_cells()
            .map(|c| (c.kx, c.ky, c.logodds.to_bits()))
            .collect::<Vec<_>>()
    };
    assert_eq!(run(), run());
}

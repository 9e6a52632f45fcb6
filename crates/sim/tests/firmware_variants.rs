//! The simulated board follows the firmware's variants (issue 18): with the elevation antenna the points
//! carry the z of the surface they came from (a wall, the floor below the radar, a table-high box), with a
//! range bias the reported range is the true one (the bins sit `bias` further), and with
//! extendedMaxVelocity a speed beyond the unambiguous one is reported unaliased.

use sim::radar::{RadarConfig, RadarSim, RadarState, Source};
use sim::world::{Pose2, World};

const RADAR_CFG: &str = include_str!("../../../config/radar.cfg");
const RADAR_3TX_CFG: &str = include_str!("../../../config/radar_3tx.cfg");

fn world(extra: &str) -> World {
    let text = format!(
        "[world]\nname = \"w\"\n[start]\nx_m = 0.0\ny_m = 0.0\n[[walls]]\nfrom = [3.0, -3.0]\nto = [3.0, 3.0]\n\
         material = \"concrete\"\n{extra}[plan]\nmode = \"sequence\"\n[[plan.steps]]\nkind = \"pause\"\nduration_s = 1.0\n"
    );
    World::from_toml_str(&text, "test").unwrap()
}

fn state(v: f64) -> RadarState {
    RadarState {
        pose: Pose2::default(),
        velocity_mps: [v, 0.0],
        height_m: 0.15,
        t_s: 0.0,
    }
}

fn frames(cfg: &str, w: &World, v: f64, n: u32) -> Vec<sim::radar::SimDetection> {
    let sim = RadarSim::new(RadarConfig::from_cfg_str(cfg).unwrap(), 7);
    (0..n).flat_map(|i| sim.frame(w, &state(v), i)).collect()
}

#[test]
fn with_the_elevation_antenna_points_carry_the_height_of_their_surface() {
    // A wall 2.5 m high at 3 m and a table-high (0.75 m) box at 1.5 m.
    let w = world("[[boxes]]\nmin = [1.5, 1.0]\nmax = [1.9, 1.6]\nmaterial = \"wood\"\nheight_m = 0.75\n");
    let dets = frames(RADAR_3TX_CFG, &w, 0.157, 20);
    let wall: Vec<_> = dets
        .iter()
        .filter(|d| d.source == Source::Surface && (d.y_m - 3.0).abs() < 0.15 && d.x_m.abs() < 0.5)
        .collect();
    assert!(wall.len() > 10, "{}", wall.len());
    let mean_z = wall.iter().map(|d| d.z_m).sum::<f64>() / wall.len() as f64;
    // The beam (±20°) sees the wall from the floor to 1.24 m: the radar at 0.15 m, so z in -0.15..1.1.
    assert!(wall.iter().all(|d| d.z_m > -0.35 && d.z_m < 1.3), "{wall:?}");
    assert!(mean_z > 0.1 && mean_z < 0.8, "wall mean z {mean_z}");
    // The floor below the radar: z near -0.15.
    let floor: Vec<_> = dets.iter().filter(|d| d.source == Source::Floor).collect();
    assert!(!floor.is_empty());
    let floor_z = floor.iter().map(|d| d.z_m).sum::<f64>() / floor.len() as f64;
    assert!((floor_z + 0.15).abs() < 0.08, "floor mean z {floor_z}");
    // The box's returns come from below its 0.75 m top: z <= 0.6 (plus the estimate's noise).
    let table: Vec<_> = dets
        .iter()
        .filter(|d| d.source == Source::Surface && d.x_m < -0.9 && d.x_m > -1.7 && d.y_m < 2.0)
        .collect();
    assert!(!table.is_empty());
    let table_z = table.iter().map(|d| d.z_m).sum::<f64>() / table.len() as f64;
    assert!(table_z < 0.6 && table_z > -0.2, "box mean z {table_z}");
    // 2 TX: z is 0 whatever the height, as the firmware reports it.
    assert!(frames(RADAR_CFG, &w, 0.157, 3).iter().all(|d| d.z_m == 0.0));
}

#[test]
fn a_range_bias_is_compensated_as_the_firmware_does() {
    let w = world("");
    let biased = RADAR_CFG.replace(
        "compRangeBiasAndRxChanPhase 0.0 ",
        "compRangeBiasAndRxChanPhase 0.05 ",
    );
    let c = RadarConfig::from_cfg_str(&biased).unwrap();
    assert_eq!(c.range_bias_m, 0.05);
    let dets = frames(&biased, &w, 0.157, 5);
    let wall: Vec<_> = dets
        .iter()
        .filter(|d| d.source == Source::Surface && d.x_m.abs() < 2.0)
        .collect();
    assert!(!wall.is_empty());
    for d in &wall {
        // On the biased grid: range = idx * step - bias.
        let bins = (d.range_m + 0.05) / c.range_step_m;
        assert!((bins - bins.round()).abs() < 1e-9, "{d:?}");
        assert!((d.y_m - 3.0).abs() < 0.1, "{d:?}");
    }
}

#[test]
fn extended_max_velocity_reports_speeds_beyond_the_unambiguous_one() {
    let w = world("");
    // radar.cfg's Doppler: ±2.35 m/s gate, ±0.95 m/s unambiguous; drive at 1.5 m/s towards the wall.
    let plain = RADAR_CFG.to_string();
    let ext = RADAR_CFG.replace("extendedMaxVelocity -1 0", "extendedMaxVelocity -1 1");
    let c = RadarConfig::from_cfg_str(&ext).unwrap();
    assert!(c.extended_max_velocity);
    assert!(c.max_velocity_mps() < 1.5 && c.max_reported_velocity_mps() > 1.5);
    // Static wall ahead, radar closing at 1.5 m/s: the point at azimuth θ moves at -1.5 cos θ m/s.
    let error = |cfg: &str| -> Vec<f64> {
        frames(cfg, &w, 1.5, 5)
            .iter()
            .filter(|d| d.source == Source::Surface && d.x_m.abs() < 2.0)
            .map(|d| d.doppler_mps + 1.5 * d.y_m / d.range_m)
            .collect()
    };
    let aliased = error(&plain);
    let unaliased = error(&ext);
    assert!(!aliased.is_empty() && !unaliased.is_empty());
    // Without the extension every such point is aliased by one Doppler span (2 x 0.95 m/s).
    assert!(aliased.iter().all(|e| e.abs() > 1.0), "{aliased:?}");
    assert!(unaliased.iter().all(|e| e.abs() < 0.2), "{unaliased:?}");
}

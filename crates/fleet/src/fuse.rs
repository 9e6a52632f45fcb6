//! Fusing aligned robot maps into one log-odds grid in the building frame.
//!
//! Each output cell takes, from every robot map, the log-odds of the robot cell under the output cell's
//! centre (transformed into that robot's frame; nearest cell), and sums them: the robots' observations are
//! independent, so their log-odds add (the same Bayes update the grid makes scan by scan), and the sum is
//! clamped to the grid's bounds. A cell no robot observed stays unknown. Deterministic: robots in the order
//! given, cells in a fixed order.

use ogm::{GridConfig, OccupancyGrid, Pose2};

/// Fuses `maps` (each with its transform robot frame → building frame) into one grid of `config`.
pub fn fuse(
    config: &GridConfig,
    maps: &[(&OccupancyGrid, Pose2)],
) -> Result<OccupancyGrid, ogm::ConfigError> {
    let mut out = OccupancyGrid::new(config.clone())?;
    let res = config.resolution_m;
    // The output box: every map's known bounds, transformed.
    let mut bb = (i32::MAX, i32::MAX, i32::MIN, i32::MIN);
    for (g, t) in maps {
        let Some((x0, y0, x1, y1)) = g.known_bounds_m() else {
            continue;
        };
        for c in [[x0, y0], [x1, y0], [x0, y1], [x1, y1]] {
            let q = crate::align::transform(*t, c);
            bb.0 = bb.0.min((q[0] / res).floor() as i32 - 1);
            bb.1 = bb.1.min((q[1] / res).floor() as i32 - 1);
            bb.2 = bb.2.max((q[0] / res).floor() as i32 + 1);
            bb.3 = bb.3.max((q[1] / res).floor() as i32 + 1);
        }
    }
    if bb.0 > bb.2 {
        return Ok(out);
    }
    let (w, h) = ((bb.2 - bb.0 + 1) as usize, (bb.3 - bb.1 + 1) as usize);
    let mut sum = vec![0f32; w * h];
    let mut seen = vec![false; w * h];
    for (g, t) in maps {
        let gres = g.resolution_m();
        let (s, c) = t.yaw_rad.sin_cos();
        for y in 0..h {
            let qy = (f64::from(bb.1) + y as f64 + 0.5) * res - t.y_m;
            for x in 0..w {
                let qx = (f64::from(bb.0) + x as f64 + 0.5) * res - t.x_m;
                // Inverse transform: p = R^T (q - t).
                let px = c * qx + s * qy;
                let py = -s * qx + c * qy;
                if let Some(lo) = g.logodds_at_key((px / gres).floor() as i32, (py / gres).floor() as i32) {
                    sum[y * w + x] += lo;
                    seen[y * w + x] = true;
                }
            }
        }
    }
    for y in 0..h {
        for x in 0..w {
            if seen[y * w + x] {
                out.set_logodds_at_key(bb.0 + x as i32, bb.1 + y as i32, Some(sum[y * w + x]));
            }
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn two_views_of_a_wall_add_up_and_unknown_stays_unknown() {
        let cfg = GridConfig::with_resolution(0.05);
        let mut a = OccupancyGrid::new(cfg.clone()).unwrap();
        a.insert_scan_octomap([0.0, 0.0], &[[2.0, 0.0]], Some(16.0));
        // Robot b started at (1, 0) facing +x: the same wall point is at (1, 0) in its frame.
        let mut b = OccupancyGrid::new(cfg.clone()).unwrap();
        b.insert_scan_octomap([0.0, 0.0], &[[1.0, 0.0]], Some(16.0));
        let tb = Pose2 {
            x_m: 1.0,
            y_m: 0.0,
            yaw_rad: 0.0,
        };
        let f = fuse(&cfg, &[(&a, Pose2::default()), (&b, tb)]).unwrap();
        let hit = a.logodds_at(2.0, 0.0).unwrap();
        assert!((f.logodds_at(2.0, 0.0).unwrap() - 2.0 * hit).abs() < 1e-5);
        // Seen by a only.
        assert!((f.logodds_at(0.5, 0.0).unwrap() - a.logodds_at(0.5, 0.0).unwrap()).abs() < 1e-5);
        assert_eq!(f.logodds_at(0.5, 3.0), None);
    }

    #[test]
    fn a_rotated_map_lands_where_its_transform_says() {
        let cfg = GridConfig::with_resolution(0.05);
        let mut b = OccupancyGrid::new(cfg.clone()).unwrap();
        b.insert_scan_octomap([0.0, 0.0], &[[3.0, 0.0]], Some(16.0));
        let t = Pose2 {
            x_m: 5.0,
            y_m: 1.0,
            yaw_rad: std::f64::consts::FRAC_PI_2,
        };
        let f = fuse(&cfg, &[(&b, t)]).unwrap();
        // The hit's cell centre (3.025, 0.025) lands at (4.975, 4.025).
        assert!(f.is_occupied(4.975, 4.025));
        assert!(f.is_free(4.975, 2.5));
        assert!(!f.is_occupied(7.0, 1.0));
    }
}

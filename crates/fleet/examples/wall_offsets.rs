//! Where each robot's map draws the walls of `fleet_floor`, placed at its true start: for every straight
//! wall of the floor, the mean signed distance (building frame, across the wall) of the occupied cells
//! within `band` of it, in the raw grid and in the wall-fitted grid the matcher sees
//! ([`fleet::align::matching_grid`]). A map whose walls sit off the truth in one axis only shows it here, apart
//! from any alignment.
//!
//! ```text
//! cargo run -p fleet --example wall_offsets -- <demo out dir> [band_m]
//! ```

use std::path::PathBuf;

use fleet::AlignConfig;
use ogm::{OccupancyGrid, Pose2};

mod common;
use common::{load_map, pose3};

/// fleet_floor's straight walls: (horizontal, position across, from, to along), m.
const WALLS: &[(bool, f64, f64, f64)] = &[
    (true, 0.0, 0.0, 16.0),
    (true, 8.0, 0.0, 16.0),
    (false, 0.0, 0.0, 8.0),
    (false, 16.0, 0.0, 8.0),
    (true, 5.0, 0.0, 2.0),
    (true, 5.0, 3.0, 7.5),
    (true, 5.0, 8.5, 13.0),
    (true, 5.0, 14.0, 16.0),
    (true, 3.0, 0.0, 3.5),
    (true, 3.0, 4.5, 11.0),
    (true, 3.0, 12.0, 16.0),
    (false, 5.5, 5.0, 8.0),
    (false, 10.5, 5.0, 8.0),
    (false, 8.0, 0.0, 3.0),
];

/// Cells counted and their mean signed offset, m.
type Offset = (usize, f64);

/// Per wall: (n, mean signed offset m); and over all horizontal / vertical walls (the y and x offsets).
fn offsets(grid: &OccupancyGrid, start: Pose2, band_m: f64, cfg: &AlignConfig) -> (Vec<Offset>, [Offset; 2]) {
    let pts = fleet::align::occupied_points(grid, cfg.occupied_probability);
    let mut per: Vec<Offset> = vec![(0, 0.0); WALLS.len()];
    for p in &pts {
        let q = fleet::align::transform(start, *p);
        // The nearest wall within the band, away from its ends.
        let mut best: Option<(usize, f64)> = None;
        for (i, &(horizontal, at, lo, hi)) in WALLS.iter().enumerate() {
            let (across, along) = if horizontal {
                (q[1] - at, q[0])
            } else {
                (q[0] - at, q[1])
            };
            if across.abs() < band_m
                && along > lo + 0.3
                && along < hi - 0.3
                && best.is_none_or(|(_, d)| across.abs() < d.abs())
            {
                best = Some((i, across));
            }
        }
        if let Some((i, d)) = best {
            per[i].0 += 1;
            per[i].1 += d;
        }
    }
    let mut axes: [Offset; 2] = [(0, 0.0); 2];
    for (i, w) in WALLS.iter().enumerate() {
        let a = usize::from(!w.0);
        axes[a].0 += per[i].0;
        axes[a].1 += per[i].1;
        if per[i].0 > 0 {
            per[i].1 /= per[i].0 as f64;
        }
    }
    for a in &mut axes {
        if a.0 > 0 {
            a.1 /= a.0 as f64;
        }
    }
    (per, axes)
}

fn main() -> Result<(), String> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let Some(dir) = args.first().map(PathBuf::from) else {
        return Err("usage: wall_offsets <demo out dir> [band_m]".into());
    };
    let band_m: f64 = args.get(1).and_then(|s| s.parse().ok()).unwrap_or(0.25);
    let text = std::fs::read_to_string(dir.join("fleet_scores.json")).map_err(|e| e.to_string())?;
    let report: serde_json::Value = serde_json::from_str(&text).map_err(|e| e.to_string())?;
    let robots = report["robots"].as_array().ok_or("no robots")?;
    let cfg = AlignConfig::default();
    for r in robots {
        let id = r["robot"].as_str().ok_or("no id")?;
        let map = load_map(&dir.join(id).join("station_map.bin"), 0.05)?;
        let start = pose3(&r["true_start"]).ok_or("no true_start")?;
        // With a third argument "fit": the map placed at its best rigid fit (where its own trajectory
        // says its frame is), so only what the map draws off its own trajectory is left.
        let start = if args.get(2).is_some_and(|a| a.contains("fit")) {
            pose3(&r["best_fit_start"]).unwrap_or(start)
        } else {
            start
        };
        let aligned = r["alignment"]
            .as_object()
            .and_then(|a| Some((a.get("x_m")?.as_f64()?, a.get("y_m")?.as_f64()?)));
        let fitted = fleet::align::matching_grid(map.grid(), &cfg);
        for (what, g) in [("raw", Some(map.grid())), ("fitted", fitted.as_ref())] {
            let Some(g) = g else { continue };
            let (per, axes) = offsets(g, start, band_m, &cfg);
            print!(
                "{dir} {id} {what:6}: y {:+.1} cm ({} cells), x {:+.1} cm ({})",
                100.0 * axes[0].1,
                axes[0].0,
                100.0 * axes[1].1,
                axes[1].0,
                dir = dir.file_name().map_or("".into(), |s| s.to_string_lossy())
            );
            if let (Some((ax, ay)), "raw") = (aligned, what) {
                print!(
                    "; aligned − true ({:+.1}, {:+.1}) cm",
                    100.0 * (ax - start.x_m),
                    100.0 * (ay - start.y_m)
                );
            }
            println!();
            if args.get(2).is_some_and(|a| a.contains("walls")) {
                for (w, (n, d)) in WALLS.iter().zip(&per) {
                    if *n > 0 {
                        println!(
                            "    {} {:.1} [{:.1}, {:.1}]: {:+.1} cm ({n})",
                            if w.0 { "y =" } else { "x =" },
                            w.1,
                            w.2,
                            w.3,
                            100.0 * d
                        );
                    }
                }
            }
        }
    }
    // Where the alignment puts each matched map, as the mean displacement of its occupied cells (not its
    // origin: a heading difference moves the origin, at the map's end, a long way), against the true start,
    // against its best rigid fit, and against where the reference (the known robot at its configured
    // start, its own map frame off the truth by its own pose errors) would want it if both maps were
    // exactly their trajectories' (known start ∘ known fit⁻¹ ∘ this fit).
    let known = robots
        .iter()
        .find(|r| r["known_start"].as_bool() == Some(true))
        .and_then(|r| Some((pose3(&r["true_start"])?, pose3(&r["best_fit_start"])?)));
    for r in robots {
        let id = r["robot"].as_str().ok_or("no id")?;
        let (Some(a), Some(t), Some(f), Some((kt, kf))) = (
            r["alignment"].as_object().and_then(|a| {
                Some(Pose2 {
                    x_m: a.get("x_m")?.as_f64()?,
                    y_m: a.get("y_m")?.as_f64()?,
                    yaw_rad: a.get("yaw_rad")?.as_f64()?,
                })
            }),
            pose3(&r["true_start"]),
            pose3(&r["best_fit_start"]),
            known,
        ) else {
            continue;
        };
        if r["known_start"].as_bool() == Some(true) {
            continue;
        }
        let map = load_map(&dir.join(id).join("station_map.bin"), 0.05)?;
        let pts = fleet::align::occupied_points(map.grid(), cfg.occupied_probability);
        let ideal = compose(compose(kt, inverse(kf)), f);
        let d = |b: Pose2| {
            let n = pts.len().max(1) as f64;
            pts.iter().fold([0.0, 0.0], |acc, p| {
                let (qa, qb) = (fleet::align::transform(a, *p), fleet::align::transform(b, *p));
                [acc[0] + (qa[0] - qb[0]) / n, acc[1] + (qa[1] - qb[1]) / n]
            })
        };
        let (dt, df, di) = (d(t), d(f), d(ideal));
        println!(
            "{} {id} aligned map − at true start ({:+.1}, {:+.1}) cm, − at fit ({:+.1}, {:+.1}) cm, − where the reference wants it ({:+.1}, {:+.1}) cm",
            dir.file_name().map_or("".into(), |s| s.to_string_lossy()),
            100.0 * dt[0],
            100.0 * dt[1],
            100.0 * df[0],
            100.0 * df[1],
            100.0 * di[0],
            100.0 * di[1]
        );
    }
    Ok(())
}

fn compose(a: Pose2, b: Pose2) -> Pose2 {
    let q = fleet::align::transform(a, [b.x_m, b.y_m]);
    Pose2 {
        x_m: q[0],
        y_m: q[1],
        yaw_rad: a.yaw_rad + b.yaw_rad,
    }
}

fn inverse(a: Pose2) -> Pose2 {
    let (s, c) = a.yaw_rad.sin_cos();
    Pose2 {
        x_m: -(c * a.x_m + s * a.y_m),
        y_m: s * a.x_m - c * a.y_m,
        yaw_rad: -a.yaw_rad,
    }
}

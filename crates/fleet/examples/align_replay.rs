//! Replays the base station's map matching offline on the maps a `radarmap demo --fleet N` run left
//! (`<out>/<robot>/station_map.bin`, the station's copy of each robot's map as one wire snapshot, and
//! `<out>/fleet_scores.json`, the true starts and the best rigid fits): each matched robot is aligned near a
//! rough start (its true start off by the demo's hint error) against the fusion of the other robots placed
//! at their true starts, and the error is printed against the true start and against the best rigid fit.
//!
//! ```text
//! cargo run --release -p fleet --example align_replay -- <demo out dir> [hint dx_m dy_m dyaw_deg [free_probability [polish_sigma_cells]]]
//! ```

use std::path::PathBuf;

use fleet::{AlignConfig, StartHint};
use ogm::{GridConfig, OccupancyGrid, Pose2};

mod common;
use common::{load_map, pose3};

fn wrap_deg(d: f64) -> f64 {
    (d + 540.0).rem_euclid(360.0) - 180.0
}

fn main() -> Result<(), String> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let Some(dir) = args.first().map(PathBuf::from) else {
        return Err("usage: align_replay <demo out dir> [hint dx_m dy_m dyaw_deg]".into());
    };
    let num = |i: usize, d: f64| args.get(i).and_then(|s| s.parse().ok()).unwrap_or(d);
    let hint_err = (num(1, 0.3), num(2, -0.2), num(3, 5.0));
    let text = std::fs::read_to_string(dir.join("fleet_scores.json")).map_err(|e| e.to_string())?;
    let report: serde_json::Value = serde_json::from_str(&text).map_err(|e| e.to_string())?;
    let robots = report["robots"].as_array().ok_or("no robots")?;
    let res = 0.05;
    let mut maps = Vec::new();
    for r in robots {
        let id = r["robot"].as_str().ok_or("no id")?.to_string();
        let map = load_map(&dir.join(&id).join("station_map.bin"), res)?;
        let start = pose3(&r["true_start"]).ok_or("no true_start")?;
        let fit = pose3(&r["best_fit_start"]);
        maps.push((id, r["known_start"].as_bool().unwrap_or(false), map, start, fit));
    }
    let mut cfg = AlignConfig::default();
    cfg.free_probability = num(4, cfg.free_probability);
    cfg.polish_sigma_cells = num(5, cfg.polish_sigma_cells);
    for (id, known, map, start, fit) in &maps {
        if *known {
            continue;
        }
        let others: Vec<(&OccupancyGrid, Pose2)> = maps
            .iter()
            .filter(|m| &m.0 != id)
            .map(|m| (m.2.grid(), m.3))
            .collect();
        let fused =
            fleet::fuse::fuse(&GridConfig::with_resolution(res), &others).map_err(|e| e.to_string())?;
        let Some(reference) = fleet::Reference::new(&fused, &cfg) else {
            return Err("empty reference".into());
        };
        let hint = StartHint {
            pose: Pose2 {
                x_m: start.x_m + hint_err.0,
                y_m: start.y_m + hint_err.1,
                yaw_rad: start.yaw_rad + hint_err.2.to_radians(),
            },
            window_m: 1.0,
            window_rad: 20f64.to_radians(),
        };
        let t0 = std::time::Instant::now();
        let r = fleet::align_maps_near(&reference, map.grid(), &cfg, Some(hint));
        let dt = t0.elapsed().as_secs_f64();
        let fit_at = fit.map(|f| fleet::score_alignment(&reference, map.grid(), f, &cfg));
        let true_at = fleet::score_alignment(&reference, map.grid(), *start, &cfg);
        match r {
            Ok(a) => {
                let e = |p: Pose2| {
                    (
                        (a.x_m - p.x_m).hypot(a.y_m - p.y_m),
                        wrap_deg((a.yaw_rad - p.yaw_rad).to_degrees()),
                    )
                };
                let (em, ed) = e(*start);
                print!(
                    "{id}: accepted score {:.3} matched {} / overlap {} ({dt:.2} s): vs true {em:.3} m {ed:.2}°",
                    a.score, a.matched, a.overlap
                );
                if let Some(f) = fit {
                    let (fm, fd) = e(*f);
                    print!("; vs fit {fm:.3} m {fd:.2}°");
                }
                println!();
            }
            Err(e) => println!("{id}: refused ({dt:.2} s): {e}"),
        }
        // Without the hint: the global search over every heading (what a wrong match would score).
        match fleet::align_maps(&reference, map.grid(), &cfg) {
            Ok(a) => println!(
                "  global search: accepted ({:.2}, {:.2}, {:.1}°) score {:.3} ({} / {}): {:.3} m, {:.2}° from the true start",
                a.x_m,
                a.y_m,
                a.yaw_rad.to_degrees(),
                a.score,
                a.matched,
                a.overlap,
                (a.x_m - start.x_m).hypot(a.y_m - start.y_m),
                wrap_deg((a.yaw_rad - start.yaw_rad).to_degrees())
            ),
            Err(e) => println!("  global search: refused: {e}"),
        }
        // Wrong poses near the start: the score must fall well below the threshold.
        for (dx, dy, dd) in [
            (1.0, 0.0, 0.0),
            (0.0, 0.5, 0.0),
            (0.0, 0.0, 10.0),
            (0.0, 0.0, 180.0),
        ] {
            let p = Pose2 {
                x_m: start.x_m + dx,
                y_m: start.y_m + dy,
                yaw_rad: start.yaw_rad + f64::to_radians(dd),
            };
            let s = fleet::score_alignment(&reference, map.grid(), p, &cfg);
            println!(
                "  wrong by ({dx}, {dy}, {dd}°): score {:.3} ({} / {})",
                s.score, s.matched, s.overlap
            );
        }
        println!(
            "  score at the true start {:.3} ({} / {}), at the best fit {}",
            true_at.score,
            true_at.matched,
            true_at.overlap,
            fit_at.map_or("-".into(), |f| format!(
                "{:.3} ({} / {})",
                f.score, f.matched, f.overlap
            ))
        );
    }
    Ok(())
}

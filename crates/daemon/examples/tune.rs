//! Parameter sweeps for map quality (developer tool): `tune WORLDS SEEDS PRESET RES [CFG_FILE] [JSON_OVERRIDE]...`
//!
//! Generates each world's simulated run per seed (with the shipped or the given radar `.cfg`), maps it with
//! the preset's config plus each JSON override (merged into the config: `{"mapping":{"min_snr_db":8}}`), and
//! prints the mean scores per override. `-` as CFG_FILE means the shipped `config/radar.cfg`.
//! With `TUNE_ENSEMBLE=N` in the environment, every seed is run under sensor models 1..=N of
//! `sim::ensemble::SensorFamily::new(1)` (`TUNE_MEMBERS=a,b` picks members), and the worst member's F1 is
//! printed beside the mean. `TUNE_ABLATE=mirror,second_trip,floor,false_alarm,angle,range,bias,imu,imu_drift,
//! imu_scale,detector,surface,materials` removes
//! those error sources from every member before generating (which one makes a world's failure).
//! `TUNE_2TX_ELEVATION=flat|band|nearest_bin` gives every member's 2-TX radar that elevation geometry instead
//! of the one it drew (`sim::radar::TwoTxElevation`; the members draw `nearest_bin` with a share of the
//! bin, and `nearest_bin` here is the whole bin; `flat` is the ensemble before issue 19's session 20).
//! `TUNE_TRUTH_POSE=1` maps every frame from the true pose (what the mapper alone loses).
//! `TUNE_ORACLE_AZ=1` gives each member's run its perfect angle calibration (`radar.azimuth_table` from
//! `sim::radar::RadarSim::azimuth_bin_truth`); `TUNE_AZ_PRINT=1` prints, per run, the true and the online
//! calibration's correction at -60°..60° (true/estimated, degrees).
//! `TUNE_DEPTH=1` prints, per run, where the map's occupied cells lie across the true walls they are on
//! (within 0.15 m of a wall's middle 80 %, in cells, positive behind the wall as the robot saw it).
//! `TUNE_PNG=DIR` writes each run's map to `DIR/WORLD_mK.png` and what the scorer counted in it to
//! `DIR/WORLD_mK.score.png` (`sim::score::score_picture`'s colours).
use radarmap::config::{Config, Preset};
use radarmap::demo::{DEMO_RADAR_CFG, demo_config};
use radarmap::eval::{generate_with_cfg, map_run_with};

/// Member `k` of the family with the error sources named in `TUNE_ABLATE` removed.
fn member(family: &sim::ensemble::SensorFamily, k: u64) -> sim::ensemble::SensorModel {
    let mut m = family.member(k);
    if let Ok(list) = std::env::var("TUNE_ABLATE") {
        for what in list.split(',') {
            if let Err(e) = m.remove_error_source(what) {
                eprintln!("TUNE_ABLATE: {e}");
            }
        }
    }
    m
}

/// `TUNE_2TX_ELEVATION=flat|band|nearest_bin` gives every member's 2-TX radar that elevation geometry
/// (`sim::radar::TwoTxElevation`, `nearest_bin` with the whole bin).
fn elevation(o: &mut sim::offline::OfflineOptions) {
    if let Ok(name) = std::env::var("TUNE_2TX_ELEVATION")
        && let Err(e) = o.set_two_tx_elevation(&name)
    {
        eprintln!("TUNE_2TX_ELEVATION: {e}");
    }
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    if args.len() < 4 {
        return Err("usage: tune WORLDS SEEDS PRESET RES [CFG_FILE|-] [JSON_OVERRIDE]...".into());
    }
    let worlds: Vec<&str> = args[0].split(',').collect();
    let seeds: u64 = args[1].parse()?;
    let preset = if args[2] == "thesis" {
        Preset::Thesis
    } else {
        Preset::Default
    };
    let res: f64 = args[3].parse()?;
    let cfg_text = match args.get(4).map(String::as_str) {
        None | Some("-") => DEMO_RADAR_CFG.to_string(),
        Some(p) => std::fs::read_to_string(p)?,
    };
    let mut overrides: Vec<String> = args.iter().skip(5).cloned().collect();
    if overrides.is_empty() {
        overrides.push("{}".into());
    }
    let opts = sim::score::ScoreOptions::default();
    let mut warm_states: std::collections::HashMap<(u64, String), ekf::AzimuthCalibrationState> =
        Default::default();
    for world_name in worlds {
        let world = sim::world::World::load_named(world_name)?;
        let ensemble: u64 = std::env::var("TUNE_ENSEMBLE")
            .ok()
            .and_then(|v| v.parse().ok())
            .unwrap_or(0);
        let member_ids: Vec<u64> = match std::env::var("TUNE_MEMBERS") {
            Ok(v) => v.split(',').filter_map(|t| t.parse().ok()).collect(),
            Err(_) => (1..=ensemble).collect(),
        };
        let family = sim::ensemble::SensorFamily::new(1);
        let mut runs = Vec::new();
        let mut run_member = Vec::new();
        if member_ids.is_empty() {
            for s in 1..=seeds {
                runs.push(generate_with_cfg(&world, s, &cfg_text)?);
                run_member.push(0u64);
            }
        } else {
            for &k in &member_ids {
                let m = member(&family, k);
                let varied = m.world(&world);
                for s in 1..=seeds {
                    let mut o = m.offline_options(s, &cfg_text);
                    elevation(&mut o);
                    runs.push(sim::offline::generate(&varied, &o)?);
                    run_member.push(k);
                }
            }
        }
        for ov in &overrides {
            let over: serde_json::Value = serde_json::from_str(ov)?;
            let (mut f1, mut p, mut r, mut g, mut fw, mut ate, mut dist) =
                (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
            let mut per_member: std::collections::BTreeMap<u64, (f64, f64, f64)> = Default::default();
            // Boresight: the estimate's error against the member's azimuth bias (the sim adds the bias to the
            // TI azimuth, clockwise, so the right correction is +bias), rad.
            let mut bore_err_sq = 0.0;
            for (run, k) in runs.iter().zip(&run_member) {
                let mut v = serde_json::to_value(demo_config(&world, preset, res))?;
                radarmap::config::merge_json(&mut v, over.clone());
                let mut config: Config = serde_json::from_value(v)?;
                if std::env::var_os("TUNE_ORACLE_AZ").is_some() && *k != 0 {
                    let mut o = member(&family, *k).offline_options(1, &cfg_text);
                    elevation(&mut o);
                    let mut radar =
                        sim::radar::RadarSim::new(sim::radar::RadarConfig::from_cfg_str(&cfg_text)?, 1);
                    radar.model = o.model;
                    config.radar.azimuth_table = radar
                        .azimuth_bin_truth()
                        .into_iter()
                        .map(|(a, b)| [a, b])
                        .collect();
                    if std::env::var_os("TUNE_ORACLE_PRINT").is_some() {
                        for p in &config.radar.azimuth_table {
                            eprintln!(
                                "m{k} {:+.4} {:+.3}°",
                                p[0],
                                (p[1].asin() - p[0].asin()).to_degrees()
                            );
                        }
                    }
                }
                let m = if std::env::var_os("TUNE_TRUTH_POSE").is_some() {
                    radarmap::eval::map_run_from_truth(run, config, &cfg_text)?
                } else if let Ok(warm) = std::env::var("TUNE_WARM") {
                    // The board's angle calibration saved by a run on `warm` first (the same member and
                    // override; learnt once per pair and kept for every world).
                    let key = (*k, ov.clone());
                    if !warm_states.contains_key(&key) {
                        let warm_world = sim::world::World::load_named(&warm)?;
                        let warm_run = if *k == 0 {
                            generate_with_cfg(&warm_world, 1, &cfg_text)?
                        } else {
                            let mm = member(&family, *k);
                            let mut o = mm.offline_options(1, &cfg_text);
                            elevation(&mut o);
                            sim::offline::generate(&mm.world(&warm_world), &o)?
                        };
                        let mut wv = serde_json::to_value(demo_config(&warm_world, preset, res))?;
                        radarmap::config::merge_json(&mut wv, over.clone());
                        let first = map_run_with(&warm_run, serde_json::from_value(wv)?, &cfg_text)?;
                        warm_states.insert(key.clone(), first.azimuth_state);
                    }
                    let start = warm_states.get(&key).ok_or("no warm state")?;
                    radarmap::eval::map_run_from_saved(run, config, &cfg_text, start)?
                } else {
                    map_run_with(run, config, &cfg_text)?
                };
                if std::env::var_os("TUNE_AZ_PRINT").is_some() {
                    // the estimate against a perfect calibration, degrees, at reported azimuths
                    let mut o = member(&family, *k).offline_options(1, &cfg_text);
                    elevation(&mut o);
                    let mut radar =
                        sim::radar::RadarSim::new(sim::radar::RadarConfig::from_cfg_str(&cfg_text)?, 1);
                    radar.model = o.model;
                    let truth = radar.azimuth_bin_truth();
                    let mut line = format!("m{k} az:");
                    for deg in [-60, -45, -30, -15, 0, 15, 30, 45, 60] {
                        let w = f64::from(deg).to_radians().sin();
                        let t = radarmap::core::table_wx(
                            &truth.iter().map(|(a, b)| [*a, *b]).collect::<Vec<_>>(),
                            w,
                        );
                        let mut g = 0.0;
                        // as applied: the even powers (the odd ones soak up even Doppler errors)
                        for (j, c) in m.azimuth_state.coefficients.iter().enumerate().rev() {
                            g = g * w + if j % 2 == 0 { *c } else { 0.0 };
                        }
                        line += &format!(
                            " {deg}:{:+.2}/{:+.2}",
                            (t.asin() - w.asin()).to_degrees(),
                            ((w + g).clamp(-1.0, 1.0).asin() - w.asin()).to_degrees()
                        );
                    }
                    eprintln!("{line}");
                }
                let sc = sim::score::score_run(&m.map, &world, &run.truth, Some(&m.estimate), &opts)?;
                if std::env::var_os("TUNE_DEPTH").is_some() {
                    eprintln!("{world_name} m{k}: {}", wall_depth(&m.map, &world, &run.truth));
                }
                if let Ok(dir) = std::env::var("TUNE_PNG") {
                    let path = std::path::Path::new(&dir).join(format!("{world_name}_m{k}.png"));
                    radarmap::eval::write_side_by_side(&[&m.map], &path)?;
                    let pic = sim::score::score_picture(&m.map, &world, &run.truth, &opts, 6)?;
                    std::fs::write(path.with_extension("score.png"), pic)?;
                }
                let bias_rad = if *k == 0 {
                    0.0
                } else {
                    member(&family, *k).radar.azimuth_bias_deg.to_radians()
                };
                bore_err_sq += (m.boresight_correction_rad - bias_rad).powi(2);
                f1 += sc.f1;
                let e = per_member.entry(*k).or_default();
                e.0 += sc.f1;
                e.1 += 1.0;
                e.2 += sc.ate_rmse_m.unwrap_or(0.0);
                p += sc.precision;
                r += sc.recall;
                g += sc.ghost_ratio;
                fw += sc.free_on_wall_ratio;
                ate += sc.ate_rmse_m.unwrap_or(0.0);
                dist += sc.distance_m;
            }
            let n = runs.len() as f64;
            let worst = per_member
                .iter()
                .map(|(k, (s, c, _))| (*k, s / c))
                .min_by(|a, b| a.1.total_cmp(&b.1))
                .unwrap_or((0, 0.0));
            let members: Vec<String> = per_member
                .iter()
                .map(|(k, (s, c, a))| format!("{k}:{:.3}/{:.2}", s / c, a / c))
                .collect();
            println!(
                "{world_name:15} F1 {:.3} worst {:.3} (m{}) P {:.3} R {:.3} ghost {:.3} freewall {:.3} ATE {:.3} m ({:.2} %) boresight err rms {:.2}°  {ov}  [{}]",
                f1 / n,
                worst.1,
                worst.0,
                p / n,
                r / n,
                g / n,
                fw / n,
                ate / n,
                100.0 * ate / dist.max(1e-9),
                (bore_err_sq / n).sqrt().to_degrees(),
                members.join(" ")
            );
        }
    }
    Ok(())
}

/// The depth histogram of `TUNE_DEPTH`: the map's occupied cells (value >= 65) within 0.15 m of a true wall's
/// middle 80 %, by their signed distance from it in cells (positive: behind the wall, seen from the nearest
/// true pose), -3..=3, and their mean depth in metres.
fn wall_depth(
    map: &ogm::OccupancyArray,
    world: &sim::world::World,
    truth: &[sim::truth::TimedPose],
) -> String {
    let segs = world.segments_in_map();
    let res = map.resolution_m;
    let mut hist = [0usize; 7];
    let (mut sum, mut n) = (0.0, 0usize);
    for (i, v) in map.data.iter().enumerate() {
        if *v < 65 {
            continue;
        }
        let (cx, cy) = (i % map.width as usize, i / map.width as usize);
        let p = [
            map.origin_x_m + (cx as f64 + 0.5) * res,
            map.origin_y_m + (cy as f64 + 0.5) * res,
        ];
        let Some(o) = truth.iter().map(|t| [t.x_m, t.y_m]).min_by(|a, b| {
            let da = (a[0] - p[0]).hypot(a[1] - p[1]);
            let db = (b[0] - p[0]).hypot(b[1] - p[1]);
            da.total_cmp(&db)
        }) else {
            continue;
        };
        let best = sim::truth::offset_from_wall(&segs, p, o, 0.15).map(|w| w.depth_m);
        if let Some(d) = best {
            sum += d;
            n += 1;
            let k = (d / res).round().clamp(-3.0, 3.0) as i64 + 3;
            if let Some(h) = hist.get_mut(k as usize) {
                *h += 1;
            }
        }
    }
    let total = n.max(1) as f64;
    let shares: Vec<String> = hist.iter().map(|h| format!("{:.2}", *h as f64 / total)).collect();
    format!(
        "occupied cells on walls by depth -3..3 cells: [{}], mean {:+.3} m ({n} cells)",
        shares.join(" "),
        sum / total
    )
}
